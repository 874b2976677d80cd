"""slamkit.experiments (see DESIGN §1)."""
