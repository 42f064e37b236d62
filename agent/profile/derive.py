"""What a profile means for the code that flies it: the odometry configuration its sensors imply,
its transforms as matrices, its camera model.

Sensor-derived odometry settings (before the profile's own ``odometry`` overrides):

- ``registration.corner_noise_floor_m`` = :data:`CORNER_FLOOR_SIGMAS` × the laser's range noise:
  a corner candidate's mean offset must stand clear of what noise alone makes.
- ``matching.gyro_heading_weight`` = σ²_FC / (σ²_FC + σ²_gyro), the FC's heading walk and the
  gyro's angle random walk per √s: the two walks weighed by each other's variance, the
  minimum-variance blend of two independent estimates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from agent.odometry.config import TamConfig
from agent.profile.model import DroneProfile
from shared import camera

FloatArray = npt.NDArray[np.float64]
CORNER_FLOOR_SIGMAS = 5.0
"""A corner needs a mean offset of 5σ of the range noise: the mean of the window's offsets has
about the noise's σ, so noise alone passes with odds of ~1e-7 per beam."""


def derived_settings(profile: DroneProfile) -> dict[str, Any]:
    """The odometry settings the profile's sensor figures imply, as a nested override dict."""
    sensors = profile.sensors
    fc_var = sensors.fc.heading_walk_deg_per_sqrt_s**2
    gyro_var = sensors.gyro.noise_density_deg_s_sqrt_hz**2
    return {
        "registration": {"corner_noise_floor_m": CORNER_FLOOR_SIGMAS * sensors.laser.range_noise_m},
        "matching": {"gyro_heading_weight": fc_var / (fc_var + gyro_var)},
    }


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` laid over it, section by section."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def odometry_config(profile: DroneProfile, overrides: dict[str, Any] | None = None) -> TamConfig:
    """The configuration the profile flies with: defaults, then what its sensors imply, then its
    ``odometry`` section, then ``overrides`` (e.g. a ``--config`` file)."""
    layered = merge(derived_settings(profile), profile.odometry)
    return TamConfig.model_validate(merge(layered, overrides or {}))


def T_base_laser_mount(profile: DroneProfile) -> FloatArray:
    """``base_link`` → ``laser_mount`` (4, 4)."""
    return profile.laser_mount.matrix()


def camera_model(profile: DroneProfile) -> tuple[camera.PinholeIntrinsics, FloatArray] | None:
    """The camera's intrinsics and ``T_base_camera``, or None without a camera section."""
    if profile.camera is None:
        return None
    k = profile.camera.intrinsics
    intrinsics = camera.PinholeIntrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    return intrinsics, profile.camera.mount.matrix()
