"""Flight controller: dead-reckoned pose (RO) that drifts like a real one, and IMU readings.

RO integrates the body-frame velocity (truth + white noise + slowly wandering bias) through its own
attitude estimate: yaw drifts (bias + random walk), roll/pitch carry a small bounded error.
Height comes from a barometer with a slow random-walk bias. Tuned so a 180 s orbit drifts
≈ 1–2 m APE RMSE (thesis Table 11-1: 1.6 m). Processed in chunks; state carries over.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from agent.sim.errors import SimError
from agent.sim.primitives import FloatArray
from agent.sim.trajectory import GRAVITY_M_S2, LoopTrajectory

FC_RATE_HZ = 100.0
FC_PERIOD_S = 1.0 / FC_RATE_HZ


@dataclass(frozen=True)
class FcNoise:
    """Drift and noise magnitudes of the flight controller's estimates."""

    velocity_white_m_s: float = 0.03
    velocity_bias_m_s: float = 0.015
    """Stationary σ of the body-velocity bias (Ornstein–Uhlenbeck, so a hover drifts boundedly)."""
    velocity_bias_time_constant_s: float = 30.0
    yaw_bias_rad_s: float = float(np.deg2rad(2.5) / 60.0)
    yaw_walk_rad_per_sqrt_s: float = float(np.deg2rad(0.02))
    tilt_error_rad: float = float(np.deg2rad(0.2))
    tilt_error_time_constant_s: float = 60.0
    """Gravity-aided attitude filter: tilt error wanders slowly (ARW ~2°/√h), not per second."""
    height_bias_walk_m_per_sqrt_s: float = 0.01
    gyro_white_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.0005
    accel_white_m_s2: float = 0.05

    def with_velocity_bias_scale(self, scale: float) -> FcNoise:
        """These figures with the body-velocity bias's σ multiplied by ``scale`` (≥ 0): a better
        or worse flight controller than the default, for calibration benchmarks."""
        if not (math.isfinite(scale) and scale >= 0.0):
            raise SimError(f"velocity bias scale must be finite and >= 0, got {scale}")
        return dataclasses.replace(self, velocity_bias_m_s=self.velocity_bias_m_s * scale)


@dataclass(frozen=True)
class FcChunk:
    """RO, IMU and truth at the FC sample times of one chunk (arrays with N rows)."""

    times_s: FloatArray
    T_odom_base_true: FloatArray
    T_odom_base_ro: FloatArray
    linear_velocity_base: FloatArray
    angular_velocity_base: FloatArray
    linear_acceleration_base: FloatArray


class FlightControllerModel:
    """Produces :class:`FcChunk` for consecutive time spans; call spans in order."""

    def __init__(
        self, trajectory: LoopTrajectory, rng: np.random.Generator, noise: FcNoise | None = None
    ) -> None:
        self._trajectory = trajectory
        self._rng = rng
        self._noise = noise or FcNoise()
        self._next_index = 0
        self._position_xy = trajectory.poses(np.zeros(1))[0][0, :2].copy()
        yaw_sign = rng.choice([-1.0, 1.0])
        self._yaw_bias = yaw_sign * self._noise.yaw_bias_rad_s * rng.uniform(0.5, 1.5)
        self._yaw_error = 0.0
        self._tilt_error = rng.normal(0.0, self._noise.tilt_error_rad, 2)
        self._velocity_bias = rng.normal(0.0, self._noise.velocity_bias_m_s, 3)
        self._height_bias = 0.0
        self._gyro_bias = rng.normal(0.0, self._noise.gyro_bias_rad_s, 3)

    def next_chunk(self, end_s: float) -> FcChunk:
        """Samples at k·10 ms from where the last chunk stopped up to (excluding) ``end_s``."""
        last = int(np.ceil(end_s * FC_RATE_HZ - 1e-9))
        index = np.arange(self._next_index, max(last, self._next_index))
        self._next_index = int(index[-1]) + 1 if index.size else self._next_index
        times = index * FC_PERIOD_S
        n, nz, rng, dt = times.size, self._noise, self._rng, FC_PERIOD_S
        truth = self._trajectory.state(times)
        sqrt_dt = np.sqrt(dt)

        yaw_steps = self._yaw_bias * dt + nz.yaw_walk_rad_per_sqrt_s * sqrt_dt * rng.normal(size=n)
        yaw_error = self._yaw_error + np.cumsum(yaw_steps)
        velocity_bias = _ou_series(
            self._velocity_bias, n, nz.velocity_bias_m_s, nz.velocity_bias_time_constant_s, rng
        )
        height_steps = nz.height_bias_walk_m_per_sqrt_s * sqrt_dt * rng.normal(size=n)
        height_bias = self._height_bias + np.cumsum(height_steps)
        tilt = _ou_series(
            self._tilt_error, n, nz.tilt_error_rad, nz.tilt_error_time_constant_s, rng
        )

        R_yaw = Rotation.from_euler("z", yaw_error[:, None]).as_matrix()
        R_tilt = Rotation.from_euler("xy", tilt).as_matrix()
        R_ro = R_yaw @ truth.R_odom_base @ R_tilt
        v_base_true = np.einsum("nji,nj->ni", truth.R_odom_base, truth.velocity)
        v_base_ro = v_base_true + velocity_bias + nz.velocity_white_m_s * rng.normal(size=(n, 3))
        v_odom_ro = np.einsum("nij,nj->ni", R_ro, v_base_ro)
        xy = self._position_xy + np.cumsum(v_odom_ro[:, :2] * dt, axis=0) - v_odom_ro[:1, :2] * dt
        if n:
            self._position_xy = xy[-1] + v_odom_ro[-1, :2] * dt
            self._yaw_error, self._height_bias = float(yaw_error[-1]), float(height_bias[-1])
            self._velocity_bias, self._tilt_error = velocity_bias[-1], tilt[-1]

        T_ro = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        T_ro[:, :3, :3] = R_ro
        T_ro[:, :2, 3] = xy
        T_ro[:, 2, 3] = truth.position[:, 2] + height_bias
        gyro = (
            truth.angular_velocity_base
            + self._gyro_bias
            + nz.gyro_white_rad_s * rng.normal(size=(n, 3))
        )
        specific_force = truth.acceleration + np.array([0.0, 0.0, GRAVITY_M_S2])
        accel = np.einsum("nji,nj->ni", truth.R_odom_base, specific_force)
        accel += nz.accel_white_m_s2 * rng.normal(size=(n, 3))
        return FcChunk(times, truth.T_odom_base, T_ro, v_base_ro, gyro, accel)


def _ou_series(
    state: FloatArray, n: int, sigma: float, time_constant_s: float, rng: np.random.Generator
) -> FloatArray:
    """n steps of an Ornstein–Uhlenbeck process per component of ``state`` (stationary σ)."""
    decay = np.exp(-FC_PERIOD_S / time_constant_s)
    shocks = sigma * np.sqrt(1.0 - decay**2) * rng.normal(size=(n, state.size))
    powers = decay ** np.arange(1, n + 1)
    # x_k = decay^k x_0 + Σ_j decay^(k-j) e_j, as a scaled cumulative sum (n·dt ≪ 700·τ).
    return np.asarray(powers[:, None] * (state + np.cumsum(shocks / powers[:, None], axis=0)))
