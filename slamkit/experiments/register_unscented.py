"""Registration of the unscented filters (ufastslam, iufastslam, hfslam)."""
