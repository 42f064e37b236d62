"""Hokuyo UTM-30LX driver: SCIP 2.0 codec, serial driver, sensor-clock estimator."""
