"""slamkit.topological (see DESIGN §1)."""
