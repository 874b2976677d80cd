"""Registration of the smoothing methods (sam, isam2)."""
