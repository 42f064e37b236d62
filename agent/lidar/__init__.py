"""LiDAR registration (thesis ch. 7): scans → ``base_link`` points → corner/surface features."""
