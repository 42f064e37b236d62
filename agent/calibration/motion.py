"""Motion-based estimate: a hand–eye problem about the spin axis.

A wrong zero angle δ rotates every sweep about the spin axis (vertical in ``base_link``), so
LiDAR odometry run with it tracks a frame turned by δ about that axis: its body-frame
displacements d_L over a window are the flight controller's d_F turned by ε ≈ −k·δ (the
odometry's RO-based deskew absorbs part of it, so 0 < k < 1). Rotations about the axis commute with
it and tell nothing: only horizontal *translation* makes δ observable, and hovering or pure
rotation is refused.

The FC's body velocity carries a slowly wandering bias b(t) (the thing that makes dead
reckoning drift), which would read as a rotation: the fit d_F = R(ε) d_L + b·W + n is solved by
generalised least squares with b marginalised under an Ornstein–Uhlenbeck prior
(:data:`FC_BIAS_SIGMA_M_S`, :data:`FC_BIAS_TIME_S`), white n estimated from the data. ε(z) is
zero at the true zero angle; a secant search over trial zero angles finds it, re-running the
odometry each time. σ is the GLS standard error at the solution.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.calibration.errors import CalibrationError, Unobservable
from agent.calibration.result import ZeroAngleEstimate, wrap_angle
from agent.odometry.config import TamConfig
from agent.odometry.pose_track import PoseTrack
from agent.offline.log_data import PoseSeries, RawLogData
from agent.offline.process import process_log
from shared.timeutil import NS_PER_S

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
logger = logging.getLogger(__name__)

METHOD = "motion"
WINDOW_S = 1.0
"""Displacements are compared over consecutive 1 s windows (≈ one sweep)."""
SETTLE_S = 2.0
"""Windows before the odometry's first corrections are left out."""
FC_BIAS_SIGMA_M_S = 0.015
"""Prior σ of the FC's body-velocity bias (per horizontal axis)."""
FC_BIAS_TIME_S = 30.0
"""Prior correlation time of that bias."""
MIN_WINDOW_MOTION_M = 0.2
"""A window counts as moving when the drone went at least this far horizontally."""
MIN_MOVING_WINDOWS = 10
MAX_SIGMA_RAD = math.radians(0.5)
"""Refuse an answer less certain than this."""
MAX_EVALUATIONS = 7
INITIAL_SLOPE = 0.8
"""dε/dz on the simulator (the odometry's deskew absorbs ~20 % of δ); refined by secant."""
MIN_SLOPE, MAX_SLOPE = 0.2, 1.5
CONVERGED_RAD = math.radians(0.01)
"""Stop when the next step is below this (the odometry itself jitters ε by ~0.01°)."""

Progress = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class HandEye:
    """One evaluation at a trial zero angle: ε (rad, FC = R(ε)·LiDAR) and its σ."""

    trial_zero_angle_rad: float
    epsilon_rad: float
    sigma_rad: float
    moving_windows: int
    span_ns: tuple[int, int]


def laser_displacements(series_T: FloatArray, origin_base: FloatArray) -> FloatArray:
    """Body-frame displacement (N−1, 3) of the laser origin between consecutive poses (N, 4, 4)."""
    p = series_T[:, :3, 3] + series_T[:, :3, :3] @ origin_base
    return np.einsum("nji,nj->ni", series_T[:-1, :3, :3], np.diff(p, axis=0))


def gls_rotation(d_fc: FloatArray, d_lidar: FloatArray, t_s: FloatArray) -> tuple[float, float]:
    """ε and σ (rad) in d_fc ≈ R_z(ε) d_lidar + bias + noise (horizontal parts; GLS, see above)."""
    eps = 0.0
    lag = np.abs(t_s[:, None] - t_s[None, :])
    K_bias = (FC_BIAS_SIGMA_M_S * WINDOW_S) ** 2 * np.exp(-lag / FC_BIAS_TIME_S)
    info = 1.0
    for _ in range(4):
        c, s = math.cos(eps), math.sin(eps)
        r = d_lidar[:, :2] @ np.array([[c, -s], [s, c]]).T
        J = np.stack([-r[:, 1], r[:, 0]], axis=1)  # ∂(R(ε) d)/∂ε
        y = d_fc[:, :2] - r
        white_var = max(float(np.mean(np.diff(y, axis=0) ** 2)) / 2.0, 1e-8)
        C = K_bias + white_var * np.eye(t_s.size)
        Ci_J = np.linalg.solve(C, J)
        info = float(np.sum(Ci_J * J))
        step = float(np.sum(Ci_J * y)) / info
        eps += step
        if abs(step) < 1e-9:
            break
    return eps, 1.0 / math.sqrt(info)


def _window_stamps(data: RawLogData) -> IntArray:
    start = data.scans[0].stamp_ns + round(SETTLE_S * NS_PER_S)
    end = min(data.scans[-1].stamp_ns, int(data.ro.stamps_ns[-1]))
    step = round(WINDOW_S * NS_PER_S)
    return np.arange(start, end, step, dtype=np.int64)


def _track(series: PoseSeries) -> PoseTrack:
    track = PoseTrack()
    track.append(series.stamps_ns, series.T)
    return track


def hand_eye(data: RawLogData, zero_angle_rad: float, config: TamConfig) -> HandEye:
    """Run the odometry with ``zero_angle_rad`` and compare its motion with the FC's."""
    trial = dataclasses.replace(data, zero_angle_rad=zero_angle_rad)
    result = process_log(trial, config)
    stamps = _window_stamps(data)
    if stamps.size < 3:
        raise Unobservable(f"motion method needs a longer log (got {data.duration_s:.1f} s)")
    origin = data.T_base_mount[:3, 3]
    d_lidar = laser_displacements(_track(result.trajectory).at(stamps), origin)
    d_fc = laser_displacements(_track(data.ro).at(stamps), origin)
    moving = np.linalg.norm(d_fc[:, :2], axis=1) >= MIN_WINDOW_MOTION_M
    n_moving = int(moving.sum())
    if n_moving < MIN_MOVING_WINDOWS:
        raise Unobservable(
            f"motion method needs horizontal flight: {n_moving} of {moving.size} one-second "
            f"windows moved ≥ {MIN_WINDOW_MOTION_M} m (hovering or turning on the spot does not "
            "show the zero angle)"
        )
    t_s = ((stamps[:-1] - stamps[0]) / NS_PER_S)[moving]
    eps, sigma = gls_rotation(d_fc[moving], d_lidar[moving], t_s)
    span = (int(stamps[:-1][moving][0]), int(stamps[1:][moving][-1]))
    return HandEye(zero_angle_rad, eps, sigma, n_moving, span)


def _describe(he: HandEye) -> str:
    trial, eps = math.degrees(he.trial_zero_angle_rad), math.degrees(he.epsilon_rad)
    return f"motion: trial zero angle {trial:.4f}° → mismatch {eps:.4f}°"


def estimate_motion(
    data: RawLogData, *, config: TamConfig | None = None, progress: Progress | None = None
) -> ZeroAngleEstimate:
    """The zero angle that makes LiDAR odometry's motion agree with the flight controller's."""
    config = config or TamConfig()
    say = progress or (lambda _msg: None)
    z_prev = data.zero_angle_rad
    he_prev = hand_eye(data, z_prev, config)
    say(_describe(he_prev))
    slope = INITIAL_SLOPE
    z = z_prev - he_prev.epsilon_rad / slope
    he = he_prev
    for _ in range(MAX_EVALUATIONS - 1):
        he = hand_eye(data, z, config)
        say(_describe(he))
        if z != z_prev:
            secant = (he.epsilon_rad - he_prev.epsilon_rad) / (z - z_prev)
            slope = secant if MIN_SLOPE < secant < MAX_SLOPE else slope  # ε rises with z
        step = -he.epsilon_rad / slope
        z_prev, he_prev = z, he
        z = z + step
        if abs(step) < CONVERGED_RAD:
            break
    else:
        logger.warning("motion: not converged after %d odometry runs", MAX_EVALUATIONS)
    if not math.isfinite(z):
        raise CalibrationError("motion method diverged")
    sigma = he.sigma_rad / max(abs(slope), 0.1)
    if sigma > MAX_SIGMA_RAD:
        raise Unobservable(
            f"motion does not determine the zero angle well enough (σ {math.degrees(sigma):.2f}° "
            f"> {math.degrees(MAX_SIGMA_RAD):.1f}°): fly farther, with more changes of direction"
        )
    return ZeroAngleEstimate(
        zero_angle_rad=wrap_angle(z),
        sigma_rad=sigma,
        method=METHOD,
        span_start_ns=he.span_ns[0],
        span_end_ns=he.span_ns[1],
        samples=he.moving_windows,
    )
