"""Registration of the filtering methods (ekf, fastslam1, fastslam2, ro-fastslam, ...)."""
