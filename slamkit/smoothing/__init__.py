"""slamkit.smoothing (see DESIGN §1)."""
