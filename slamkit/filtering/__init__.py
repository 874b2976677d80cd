"""slamkit.filtering (see DESIGN §1)."""
