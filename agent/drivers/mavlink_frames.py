"""MAVLink NED/FRD ↔ our ENU/FLU (REP-103/105), in one place (pure functions).

MAVLink local frames are NED (x north, y east, z down) and body frames FRD (x forward, y right,
z down); ours are ``odom`` ENU (x east, y north, z up) and ``base_link`` FLU. Both changes of
axes are symmetric involutions, so each map is its own inverse:

- vectors in the world frame: NED → ENU is (x, y, z) → (y, x, −z);
- vectors in the body frame: FRD → FLU is (x, y, z) → (x, −y, −z);
- attitude: R_enu_flu = R_enu_ned · R_ned_frd · R_frd_flu.

MAVLink quaternions are (w, x, y, z) of R_ned_frd; ATTITUDE Euler angles are yaw-pitch-roll
(intrinsic Z-Y-X) of the same rotation.

IMU vectors (HIGHRES_IMU / SCALED_IMU gyro and accelerometer) are body-frame FRD; the
accelerometer measures specific force (a level vehicle at rest reads (0, 0, −g) in FRD, i.e.
(0, 0, +g) in FLU, as sensor_msgs/Imu expects), so it changes axes like any body vector.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

FloatArray = npt.NDArray[np.float64]

R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def ned_to_enu(v_ned: npt.ArrayLike) -> FloatArray:
    """World-frame vector(s) (..., 3) NED → ENU (also ENU → NED)."""
    return np.asarray(v_ned, dtype=np.float64) @ R_ENU_NED.T


def frd_to_flu(v_frd: npt.ArrayLike) -> FloatArray:
    """Body-frame vector(s) (..., 3) FRD → FLU (also FLU → FRD)."""
    return np.asarray(v_frd, dtype=np.float64) @ R_FLU_FRD.T


enu_to_ned = ned_to_enu
flu_to_frd = frd_to_flu


def R_enu_flu_from_ned_frd(R_ned_frd: npt.ArrayLike) -> FloatArray:
    """Attitude (3, 3) of FRD in NED → FLU in ENU."""
    return R_ENU_NED @ np.asarray(R_ned_frd, dtype=np.float64) @ R_FLU_FRD.T


def R_ned_frd_from_enu_flu(R_enu_flu: npt.ArrayLike) -> FloatArray:
    """Attitude (3, 3) of FLU in ENU → FRD in NED."""
    return R_ENU_NED.T @ np.asarray(R_enu_flu, dtype=np.float64) @ R_FLU_FRD


def R_ned_frd_from_euler(roll: float, pitch: float, yaw: float) -> FloatArray:
    """MAVLink ATTITUDE angles (rad) → R_ned_frd."""
    return np.asarray(Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix())


def euler_from_R_ned_frd(R_ned_frd: npt.ArrayLike) -> tuple[float, float, float]:
    """R_ned_frd → MAVLink ATTITUDE angles ``(roll, pitch, yaw)`` (rad)."""
    R = np.asarray(R_ned_frd, dtype=np.float64)
    yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
    return float(roll), float(pitch), float(yaw)


def q_enu_flu_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """MAVLink ATTITUDE angles (rad) → quaternion ``(x, y, z, w)`` of R_enu_flu, ``w >= 0``.

    Closed form (no matrices, as it runs per ATTITUDE at 100 Hz): q_ned_frd = q_z(yaw) ·
    q_y(pitch) · q_x(roll), then q_enu_flu = q_enu_ned · q_ned_frd · q_frd_flu with the two
    axis changes' half-turns q_enu_ned = (√½, √½, 0; 0) and q_frd_flu = (1, 0, 0; 0).
    """
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    q = (x + y, x - y, w - z, w + z)
    k = math.sqrt(0.5) if q[3] >= 0 else -math.sqrt(0.5)
    return tuple(k * c for c in q)


def imu_from_mavlink(
    R_ned_frd: npt.ArrayLike, gyro_frd_rad_s: npt.ArrayLike, accel_frd_m_s2: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """FC attitude, gyro, specific force (NED/FRD) → ``(R_odom_base, w_base, a_base)`` (ENU/FLU)."""
    return (
        R_enu_flu_from_ned_frd(R_ned_frd),
        frd_to_flu(gyro_frd_rad_s),
        frd_to_flu(accel_frd_m_s2),
    )


def imu_to_mavlink(
    R_odom_base: npt.ArrayLike, w_base_rad_s: npt.ArrayLike, a_base_m_s2: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ENU/FLU attitude, gyro and specific force → ``(R_ned_frd, gyro_frd, accel_frd)``."""
    return R_ned_frd_from_enu_flu(R_odom_base), flu_to_frd(w_base_rad_s), flu_to_frd(a_base_m_s2)


def odometry_from_mavlink(
    position_ned: npt.ArrayLike,
    q_wxyz_ned_frd: npt.ArrayLike,
    velocity_frd: npt.ArrayLike,
    angular_velocity_frd: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """MAVLink ODOMETRY fields → (T_odom_base (4, 4), v_base (3,), w_base (3,)) in ENU/FLU."""
    w, x, y, z = np.asarray(q_wxyz_ned_frd, dtype=np.float64)
    R_ned_frd = Rotation.from_quat([x, y, z, w]).as_matrix()
    T_odom_base = np.eye(4)
    T_odom_base[:3, :3] = R_enu_flu_from_ned_frd(R_ned_frd)
    T_odom_base[:3, 3] = ned_to_enu(position_ned)
    return T_odom_base, frd_to_flu(velocity_frd), frd_to_flu(angular_velocity_frd)


def odometry_to_mavlink(
    T_odom_base: npt.ArrayLike,
    linear_velocity_base: npt.ArrayLike,
    angular_velocity_base: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """ENU/FLU odometry → (position_ned, q_wxyz_ned_frd, velocity_frd, angular_velocity_frd)."""
    T = np.asarray(T_odom_base, dtype=np.float64)
    x, y, z, w = Rotation.from_matrix(R_ned_frd_from_enu_flu(T[:3, :3])).as_quat()
    q_wxyz = np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)
    return (
        enu_to_ned(T[:3, 3]),
        q_wxyz,
        flu_to_frd(linear_velocity_base),
        flu_to_frd(angular_velocity_base),
    )
