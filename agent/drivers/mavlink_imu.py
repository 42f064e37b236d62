"""The flight controller's IMU from MAVLink: HIGHRES_IMU or SCALED_IMU (+ ATTITUDE) → ``Imu``.

HIGHRES_IMU carries gyro (rad/s) and specific force (m/s²) as floats with ``time_usec``;
SCALED_IMU carries them as int16 mrad/s and mG with ``time_boot_ms``. Both are body FRD and
become ``sensor_msgs/Imu`` in ``base_link`` (FLU) with the orientation of the latest ATTITUDE
(R_ned_frd → R_enu_flu, as a quaternion), via :mod:`agent.drivers.mavlink_frames`. Pure
functions, no I/O.

Covariances follow REP-145: the gyro's and accelerometer's from the sensor's noise density over
the FC's output band (:class:`ImuNoise`); the orientation's all zeros ("unknown"), since ATTITUDE
carries no uncertainty; and ``orientation_covariance[0] = -1`` when no recent ATTITUDE exists.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from shared import conversions, msgs

FloatArray = npt.NDArray[np.float64]

IMU_RATE_HZ = 100.0
"""Rate asked of the FC for HIGHRES_IMU and ATTITUDE: the raw log's ``/imu/data`` rate, which
PX4 and ArduPilot both stream to a companion computer on request."""
IMU_INTERVAL_US = round(1e6 / IMU_RATE_HZ)
STANDARD_GRAVITY_M_S2 = 9.80665
MILLI_G_M_S2 = STANDARD_GRAVITY_M_S2 / 1000.0
"""SCALED_IMU's accelerometer unit, mG (the MAVLink message definition)."""
MILLIRAD = 1e-3
"""SCALED_IMU's gyro unit, mrad/s."""
NS_PER_US = 1_000
NS_PER_MS = 1_000_000

HIGHRES_IMU = "HIGHRES_IMU"
SCALED_IMU = "SCALED_IMU"
IMU_MESSAGE_IDS = {
    HIGHRES_IMU: mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    SCALED_IMU: mavlink.MAVLINK_MSG_ID_SCALED_IMU,
}


@dataclass(frozen=True)
class ImuNoise:
    """White noise of the FC's IMU samples, for the ``Imu`` covariances.

    The defaults are the noisier end of the IMUs on Pixhawk-class boards (Bosch BMI055/BMI088
    gyro 0.014 °/s/√Hz, BMI055 accelerometer 150 µg/√Hz; TDK ICM-42688-P: 0.0028 °/s/√Hz,
    70 µg/√Hz), integrated over the Nyquist band of the 100 Hz stream (50 Hz), which PX4's
    default 30–40 Hz low-pass cut-offs roughly fill. Airframe vibration comes on top in flight.
    """

    gyro_noise_density_rad_s_sqrt_hz: float = math.radians(0.014)
    accel_noise_density_m_s2_sqrt_hz: float = 150e-6 * STANDARD_GRAVITY_M_S2
    bandwidth_hz: float = IMU_RATE_HZ / 2.0

    @functools.cached_property
    def gyro_covariance(self) -> FloatArray:
        """(3, 3) (rad/s)²."""
        return np.eye(3) * self.gyro_noise_density_rad_s_sqrt_hz**2 * self.bandwidth_hz

    @functools.cached_property
    def accel_covariance(self) -> FloatArray:
        """(3, 3) (m/s²)²."""
        return np.eye(3) * self.accel_noise_density_m_s2_sqrt_hz**2 * self.bandwidth_hz


@dataclass(frozen=True)
class ImuReading:
    """One IMU sample as the FC sent it: FC time (ns, its own base), FRD gyro and specific force."""

    fc_ns: int
    gyro_frd_rad_s: tuple[float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    source: str
    """HIGHRES_IMU | SCALED_IMU"""


def _finite(values: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) for v in values)


def reading_from_highres(m: Any) -> ImuReading | None:
    """A HIGHRES_IMU message's sample (``None`` if gyro or accelerometer are not finite)."""
    gyro = (float(m.xgyro), float(m.ygyro), float(m.zgyro))
    accel = (float(m.xacc), float(m.yacc), float(m.zacc))
    if not (_finite(gyro) and _finite(accel)):
        return None
    return ImuReading(int(m.time_usec) * NS_PER_US, gyro, accel, HIGHRES_IMU)


def reading_from_scaled(m: Any) -> ImuReading:
    """A SCALED_IMU message's sample, converted from mrad/s and mG."""
    gyro = (m.xgyro * MILLIRAD, m.ygyro * MILLIRAD, m.zgyro * MILLIRAD)
    accel = (m.xacc * MILLI_G_M_S2, m.yacc * MILLI_G_M_S2, m.zacc * MILLI_G_M_S2)
    return ImuReading(int(m.time_boot_ms) * NS_PER_MS, gyro, accel, SCALED_IMU)


def imu_message(
    stamp_ns: int,
    reading: ImuReading,
    q_enu_flu_xyzw: tuple[float, ...] | None,
    noise: ImuNoise,
) -> msgs.Imu:
    """``sensor_msgs/Imu`` in ``base_link`` (FLU) at host time ``stamp_ns``.

    ``q_enu_flu_xyzw`` is the FC's attitude (from ATTITUDE, in ENU/FLU); ``None``: no
    orientation estimate. The covariances are isotropic, so FRD and FLU share them.
    """
    return conversions.imu_msg(
        stamp_ns,
        None,
        frames.frd_to_flu(reading.gyro_frd_rad_s),
        frames.frd_to_flu(reading.accel_frd_m_s2),
        orientation_xyzw=q_enu_flu_xyzw,
        angular_velocity_covariance=noise.gyro_covariance,
        linear_acceleration_covariance=noise.accel_covariance,
    )
