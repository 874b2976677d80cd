"""slamkit.experiments (see docs/architecture.md)."""
