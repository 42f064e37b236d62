"""The onboard side: sensor sources (simulator, drivers), registration, odometry, raw logs."""
