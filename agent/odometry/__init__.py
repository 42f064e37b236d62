"""LiDAR odometry (thesis ch. 8) and mapping: sweep matching that corrects the FC's RO."""
