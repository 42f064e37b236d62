"""The calibration manoeuvre — what to fly — and how far a flight has got, from FC poses alone.

A wrong zero angle turns the LiDAR odometry's displacements, so its signature is *across* the
direction of travel and flips sign when the drone reverses; the FC's body-velocity bias adds the
same way whichever way the drone flies. The bias wanders, so what separates the two is how hard
and how often the drone reverses (the motion estimate's information grows with the integral of
the squared horizontal acceleration over the bias's diffusion), not the distance flown: brisk
short legs, heading held. Legs along the nose and across it see the two horizontal axes of the
FC's error, so an axis the FC gets worse than the other cannot hide.

:func:`manoeuvre_progress` predicts, without running the odometry, the σ the motion estimate
would reach on the poses so far (the FC's own displacements stand in for the LiDAR's, which
differ only by the small rotation being measured) and counts the legs flown: cheap enough to
call every second on the last two minutes of poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.calibration.errors import CalibrationError
from agent.calibration.fc_prior import FcBiasPrior
from agent.calibration.hand_eye import ODOMETRY_ROTATION_SIGMA_RAD, rotation_sigma
from agent.calibration.windows import (
    MIN_MOVING_WINDOWS,
    MIN_WINDOW_MOTION_M,
    pose_windows,
    track,
    window_edges,
)
from agent.offline.log_data import PoseSeries
from shared.timeutil import NS_PER_S

FloatArray = npt.NDArray[np.float64]

LEGS_PER_DIRECTION = 16
"""Legs along the nose, then as many across it (the simulator's ``calibration`` scenario)."""
MANOEUVRE = (
    "Hold the heading, in open space with structure in view. Fly 4 m legs back and forth "
    "along the nose, stopping and reversing briskly every 2 s (up to 4.5 m/s², 25° of tilt, "
    f"3.7 m/s at mid-leg), {LEGS_PER_DIRECTION} legs; then {LEGS_PER_DIRECTION} the same way "
    "across the nose. About 70 s."
)
"""What to fly, for the operator's page."""
TARGET_SIGMA_RAD = math.radians(0.05)
"""The manoeuvre is done when the predicted σ is below this (2σ ≤ 0.1°)."""
MAX_HISTORY_S = 120.0
"""Only the last two minutes of poses are looked at (the manoeuvre takes about 70 s)."""
MIN_LEG_M = 1.5
"""A leg counts when the drone went at least this far one way (under half the 4 m asked for)."""
LEG_SAMPLE_S = 0.1
"""Poses are resampled at 10 Hz to find the legs (a leg takes 2 s)."""
MOVING_M_S = 0.3
"""Below this speed along an axis the drone is reversing or hovering: no leg direction."""
AXIS_DOMINANCE = 2.0
"""A sample belongs to the along (across) legs when its speed along (across) the nose is at
least twice the other component."""
PREDICTED_WHITE_M = 0.003
PREDICTED_POSE_M = 0.0015
"""White noise per window (the FC's velocity noise over 1 s) and the LiDAR odometry's pose
noise that the prediction assumes (m): the levels the motion estimator measured (posterior
means 2–4 mm and 1–2 mm) on the calibration benchmark's tuning flights."""


@dataclass(frozen=True, slots=True)
class ManoeuvreProgress:
    """How far the calibration manoeuvre has got: the σ the motion estimate would reach on the
    poses so far (rad; inf before any motion), the legs flown along and across the nose, and the
    fraction done (0–1: the smaller of the information and the legs asked for)."""

    predicted_sigma_rad: float
    along_legs: int
    across_legs: int
    fraction: float

    @property
    def along_missing(self) -> int:
        return max(0, LEGS_PER_DIRECTION - self.along_legs)

    @property
    def across_missing(self) -> int:
        return max(0, LEGS_PER_DIRECTION - self.across_legs)

    @property
    def done(self) -> bool:
        return self.fraction >= 1.0

    def message(self) -> str:
        """One line for the pilot: what is still to fly."""
        sigma = (
            "no motion yet"
            if not math.isfinite(self.predicted_sigma_rad)
            else f"σ ≈ {math.degrees(self.predicted_sigma_rad):.3f}°"
        )
        if self.done:
            return f"manoeuvre complete ({sigma}): land or hover, then estimate"
        todo = []
        if self.along_missing:
            todo.append(f"{_legs(self.along_missing)} along the nose")
        if self.across_missing:
            todo.append(f"{_legs(self.across_missing)} across it")
        if not todo:
            todo.append("more brisk reversals")
        return f"{round(100 * self.fraction)} % ({sigma}): fly {' and '.join(todo)}"


def _legs(n: int) -> str:
    return f"{n} leg" if n == 1 else f"{n} legs"


def count_legs(fc: PoseSeries) -> tuple[int, int]:
    """Legs flown along and across the nose in ``fc`` (see the constants)."""
    if len(fc) < 2:
        return 0, 0
    t0, t1 = int(fc.stamps_ns[0]), int(fc.stamps_ns[-1])
    step = round(LEG_SAMPLE_S * NS_PER_S)
    stamps = np.arange(t0, t1 + 1, step, dtype=np.int64)
    if stamps.size < 3:
        return 0, 0
    T = track(fc).at(stamps)
    heading = np.arctan2(T[:-1, 1, 0], T[:-1, 0, 0])
    dp = np.diff(T[:, :2, 3], axis=0)
    c, s = np.cos(heading), np.sin(heading)
    along = c * dp[:, 0] + s * dp[:, 1]  # body-frame displacement per sample, heading held
    across = -s * dp[:, 0] + c * dp[:, 1]
    moving = MOVING_M_S * LEG_SAMPLE_S
    label = np.zeros(along.size, dtype=np.int64)
    is_along = (np.abs(along) > moving) & (np.abs(along) >= AXIS_DOMINANCE * np.abs(across))
    is_across = (np.abs(across) > moving) & (np.abs(across) >= AXIS_DOMINANCE * np.abs(along))
    label[is_along] = np.sign(along[is_along]).astype(np.int64)
    label[is_across] = 2 * np.sign(across[is_across]).astype(np.int64)
    keep = label != 0
    label, dist = label[keep], np.where(np.abs(label[keep]) == 1, along[keep], across[keep])
    if label.size == 0:
        return 0, 0
    starts = np.flatnonzero(np.concatenate([[True], label[1:] != label[:-1]]))
    run_dist = np.abs(np.add.reduceat(dist, starts))
    legs = label[starts][run_dist >= MIN_LEG_M]
    return int(np.sum(np.abs(legs) == 1)), int(np.sum(np.abs(legs) == 2))


def predicted_sigma(
    fc: PoseSeries, prior: FcBiasPrior, origin_base: FloatArray | None = None
) -> float:
    """The σ (rad) the motion estimate would reach on the FC poses ``fc`` with the FC's bias at
    the prior's level; infinite until the drone has moved in enough windows for the motion
    method to answer at all."""
    if len(fc) < 2:
        return math.inf
    edges = window_edges(int(fc.stamps_ns[0]), int(fc.stamps_ns[-1]))
    if edges.size < MIN_MOVING_WINDOWS + 1:
        return math.inf
    windows = pose_windows(fc, np.zeros(3) if origin_base is None else origin_base, edges)
    moving = np.linalg.norm(windows.d_fc, axis=1) >= MIN_WINDOW_MOTION_M
    if int(moving.sum()) < MIN_MOVING_WINDOWS:
        return math.inf
    sigma = rotation_sigma(
        windows,
        bias_sigma_m_s=prior.sigma_m_s,
        bias_time_s=prior.time_s,
        white_m=PREDICTED_WHITE_M,
        pose_m=PREDICTED_POSE_M,
    )
    return math.hypot(sigma, ODOMETRY_ROTATION_SIGMA_RAD)


def manoeuvre_progress(
    fc: PoseSeries,
    *,
    fc_prior: FcBiasPrior | None = None,
    T_base_mount: FloatArray | None = None,
) -> ManoeuvreProgress:
    """Progress of the calibration manoeuvre over the last :data:`MAX_HISTORY_S` of the FC's
    poses ``fc`` (RO). ``fc_prior`` gives the FC's bias level the prediction assumes (a drone
    profile's figures); ``T_base_mount`` places the laser (default: at the body origin, which
    changes the prediction by well under 1 %)."""
    prior = fc_prior or FcBiasPrior()
    if len(fc) and np.any(np.diff(fc.stamps_ns) <= 0):
        raise CalibrationError("FC poses must have increasing stamps")
    if len(fc):
        start = int(fc.stamps_ns[-1]) - round(MAX_HISTORY_S * NS_PER_S)
        first = max(0, int(np.searchsorted(fc.stamps_ns, start)) - 1)
        fc = PoseSeries(fc.stamps_ns[first:], fc.T[first:])
    along, across = count_legs(fc)
    origin = None if T_base_mount is None else np.asarray(T_base_mount)[:3, 3]
    sigma = predicted_sigma(fc, prior, origin)
    info_fraction = 0.0 if not math.isfinite(sigma) else (TARGET_SIGMA_RAD / sigma) ** 2
    legs_done = min(along, LEGS_PER_DIRECTION) + min(across, LEGS_PER_DIRECTION)
    fraction = float(min(1.0, info_fraction, legs_done / (2 * LEGS_PER_DIRECTION)))
    return ManoeuvreProgress(sigma, along, across, fraction)
