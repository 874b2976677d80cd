"""The simulated home with walls and a 2D lidar (sim-home), for topological SLAM."""
