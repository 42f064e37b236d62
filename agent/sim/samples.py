"""Plain-numpy samples the simulator yields; stamps are integer epoch nanoseconds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating[Any]]


@dataclass(frozen=True)
class ScanSample:
    """One Hokuyo scan. ``stamp_ns`` = beam 0 time; beam k at stamp + k·BEAM_PERIOD_S.

    ``ranges`` float32 (1081,) m; +inf = no return or beyond 30 m, −inf = below 0.1 m (REP-117).
    """

    stamp_ns: int
    ranges: npt.NDArray[np.float32]


@dataclass(frozen=True)
class EncoderSample:
    """MX-28 reading: raw encoder angle in [0, 2π) rad (4096 ticks, no zero angle), rad/s."""

    stamp_ns: int
    position_rad: float
    velocity_rad_s: float


@dataclass(frozen=True)
class FcSample:
    """Flight-controller odometry (RO): T_odom_base (4, 4); twist in base_link (REP-105)."""

    stamp_ns: int
    T_odom_base_ro: FloatArray
    linear_velocity_base: FloatArray
    angular_velocity_base: FloatArray


@dataclass(frozen=True)
class GroundTruthSample:
    """True pose T_odom_base (4, 4)."""

    stamp_ns: int
    T_odom_base_true: FloatArray


@dataclass(frozen=True)
class ImuSample:
    """IMU: fused orientation R_odom_base (3, 3) (the FC's, drifting in yaw), gyro rad/s (3,),
    specific force m/s² (3,), both in base_link."""

    stamp_ns: int
    R_odom_base: FloatArray
    angular_velocity_base: FloatArray
    linear_acceleration_base: FloatArray


SimEvent = ScanSample | EncoderSample | FcSample | GroundTruthSample | ImuSample
