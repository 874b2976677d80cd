"""slamkit.evaluation (see DESIGN §1)."""
