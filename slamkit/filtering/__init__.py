"""slamkit.filtering (see docs/architecture.md)."""
