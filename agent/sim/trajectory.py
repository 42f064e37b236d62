"""Ground-truth 6-DoF trajectories: closed periodic splines through waypoints.

Position and yaw are periodic cubic splines in time (yaw may gain whole turns per loop), so any
duration just repeats the loop. Roll and pitch follow from the acceleration as a quadrotor's do
(differential flatness: body z along a + g ẑ), which keeps the tilt ≈ a/g.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from agent.sim.errors import SimError
from agent.sim.primitives import FloatArray

GRAVITY_M_S2 = 9.80665
MIN_SEGMENT_S = 1.0
ANGULAR_RATE_STEP_S = 1e-3
"""Half step of the central difference that gives the body angular velocity."""


@dataclass(frozen=True)
class Waypoint:
    """A position (m, odom) and yaw (rad) the trajectory passes through."""

    x: float
    y: float
    z: float
    yaw_rad: float


@dataclass(frozen=True)
class TrajectoryState:
    """Truth at N times: odom positions, velocities, accelerations (N, 3), R_odom_base (N, 3, 3),
    body angular velocity (N, 3) rad/s."""

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    R_odom_base: FloatArray
    angular_velocity_base: FloatArray

    @property
    def T_odom_base(self) -> FloatArray:
        """Homogeneous poses (N, 4, 4)."""
        n = self.position.shape[0]
        T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        T[:, :3, :3] = self.R_odom_base
        T[:, :3, 3] = self.position
        return T


class LoopTrajectory:
    """A closed loop through waypoints at a cruise speed and a yaw-rate limit, repeating forever.

    ``times_s`` instead fixes when the loop passes each waypoint: ``len(waypoints) + 1``
    increasing times from 0, the last the period (back at the first waypoint); speed and
    yaw-rate limit are then not used.
    """

    def __init__(
        self,
        waypoints: list[Waypoint],
        speed_m_s: float,
        max_yaw_rate_rad_s: float,
        *,
        times_s: Sequence[float] | None = None,
    ) -> None:
        pts = np.array([[w.x, w.y, w.z] for w in waypoints] + [[waypoints[0].x, waypoints[0].y,
                       waypoints[0].z]])  # fmt: skip
        yaws = np.unwrap(np.array([w.yaw_rad for w in waypoints] + [waypoints[0].yaw_rad]))
        if times_s is None:
            seg_len = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            seg_t = np.maximum.reduce(
                [seg_len / speed_m_s, np.abs(np.diff(yaws)) / max_yaw_rate_rad_s,
                 np.full(seg_len.shape, MIN_SEGMENT_S)]
            )  # fmt: skip
            times = np.concatenate([[0.0], np.cumsum(seg_t)])
        else:
            times = np.asarray(times_s, dtype=np.float64)
            if (
                times.shape != (len(waypoints) + 1,)
                or times[0] != 0.0
                or np.any(np.diff(times) <= 0)
            ):
                raise SimError("times_s: one increasing time per waypoint from 0, then the period")
        self.period_s = float(times[-1])
        self._yaw_gain_rad = float(yaws[-1] - yaws[0])
        self._yaw_offset_rad = 0.0
        residual = yaws - self._yaw_gain_rad * times / self.period_s
        self._position = CubicSpline(times, pts, bc_type="periodic")
        self._yaw = CubicSpline(times, residual, bc_type="periodic")

    def turned(self, yaw_offset_rad: float) -> LoopTrajectory:
        """The same loop with every heading turned by ``yaw_offset_rad`` (positions unchanged)."""
        out = copy.copy(self)
        out._yaw_offset_rad = self._yaw_offset_rad + float(yaw_offset_rad)
        return out

    def _yaw_at(self, t: FloatArray, nu: int = 0) -> FloatArray:
        tau = np.mod(t, self.period_s)
        value = np.asarray(self._yaw(tau, nu))
        if nu == 0:
            turns = np.floor(t / self.period_s)
            return value + self._yaw_gain_rad * (tau / self.period_s + turns) + self._yaw_offset_rad
        if nu == 1:
            return value + self._yaw_gain_rad / self.period_s
        return value

    def _rotation(self, t: FloatArray) -> FloatArray:
        tau = np.mod(t, self.period_s)
        acc = np.asarray(self._position(tau, 2))
        return _flat_attitude(acc, self._yaw_at(t))

    def poses(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions (N, 3) and R_odom_base (N, 3, 3) at times (N,) s since the start."""
        t = np.asarray(times_s, dtype=np.float64)
        return np.asarray(self._position(np.mod(t, self.period_s))), self._rotation(t)

    def state(self, times_s: FloatArray) -> TrajectoryState:
        """Full truth state at times (N,) s since the start."""
        t = np.asarray(times_s, dtype=np.float64)
        tau = np.mod(t, self.period_s)
        h = ANGULAR_RATE_STEP_S
        rel = np.einsum("nji,njk->nik", self._rotation(t - h), self._rotation(t + h))
        omega = Rotation.from_matrix(rel).as_rotvec() / (2.0 * h)
        return TrajectoryState(
            position=np.asarray(self._position(tau)),
            velocity=np.asarray(self._position(tau, 1)),
            acceleration=np.asarray(self._position(tau, 2)),
            R_odom_base=self._rotation(t),
            angular_velocity_base=omega,
        )

    def yaw_rate(self, times_s: FloatArray) -> FloatArray:
        """Yaw rate (N,) rad/s."""
        return self._yaw_at(np.asarray(times_s, dtype=np.float64), nu=1)


def _flat_attitude(acceleration: FloatArray, yaw_rad: FloatArray) -> FloatArray:
    """R_odom_base whose z axis is along a + g ẑ and whose heading is ``yaw_rad`` (N, 3, 3)."""
    thrust = acceleration + np.array([0.0, 0.0, GRAVITY_M_S2])
    z_b = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    x_c = np.stack([np.cos(yaw_rad), np.sin(yaw_rad), np.zeros_like(yaw_rad)], axis=1)
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b, axis=1, keepdims=True)
    x_b = np.cross(y_b, z_b)
    return np.stack([x_b, y_b, z_b], axis=2)
