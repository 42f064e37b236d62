"""Laser zero-angle calibration (issue #7): estimators over recorded data, pure functions.

- :func:`estimate_wall`: standing still, nose square to a flat wall (RANSAC plane normal yaw).
- :func:`estimate_motion`: LiDAR odometry's motion against the flight controller's.
- :func:`estimate_zero_angle`: either by name, or ``auto`` by observability.
"""

from __future__ import annotations

from agent.calibration.errors import CalibrationError, Unobservable
from agent.calibration.estimate import CHOICES, estimate_zero_angle
from agent.calibration.motion import estimate_motion
from agent.calibration.result import ZeroAngleEstimate, wrap_angle
from agent.calibration.wall import estimate_wall

__all__ = [
    "CHOICES",
    "CalibrationError",
    "Unobservable",
    "ZeroAngleEstimate",
    "estimate_motion",
    "estimate_wall",
    "estimate_zero_angle",
    "wrap_angle",
]
