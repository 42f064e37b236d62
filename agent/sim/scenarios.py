"""Named flight scenarios in the simulated hangar.

Each builds a closed-loop truth trajectory (repeated for any duration); the seed jitters the
waypoints by a few decimetres so flights differ but stay clear of the geometry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.sim.trajectory import LoopTrajectory, Waypoint

DEFAULT_ZERO_ANGLE_RAD = 0.0375
"""The true laser zero angle (≈ 2.15°) unless a scenario says otherwise."""
WAYPOINT_JITTER_M = 0.25
CRUISE_SPEED_M_S = 1.5
CLOSE_PASS_SPEED_M_S = 0.8
SPRINT_SPEED_M_S = 2.5
MAX_YAW_RATE_RAD_S = float(np.deg2rad(40.0))
SPRINT_YAW_RATE_RAD_S = float(np.deg2rad(90.0))

# (x, y, z) m around the aircraft (nose +x at x = 17.5, wing tips y = ±17, fin top z = 12).
_ORBIT_XYZ = (
    (22.0, 0.0, 5.0), (13.0, 5.5, 5.5), (7.5, 9.0, 4.5), (2.5, 17.0, 4.5), (-5.0, 21.0, 5.0),
    (-10.5, 13.0, 5.0), (-13.5, 9.5, 7.0), (-23.0, 0.0, 9.0), (-13.5, -9.5, 7.5),
    (-10.5, -13.0, 5.5), (-5.0, -21.0, 4.5), (2.5, -17.0, 4.0), (7.5, -9.0, 5.0),
    (13.0, -5.5, 6.0),
)  # fmt: skip

# Along the fuselage side ≈ 1.4 m from the skin (axis at y = 0, z = 4, radius 2).
_CLOSE_PASS_XYZ = (
    (18.5, 3.6, 5.5), (14.0, 3.3, 5.0), (9.0, 3.3, 5.0), (4.0, 3.3, 5.0), (-1.0, 3.3, 5.0),
    (-6.0, 3.3, 5.0), (-10.0, 3.4, 5.2),
    (-13.0, 9.5, 6.5), (-22.0, 0.0, 8.0), (-13.0, -9.5, 6.5), (-10.0, -3.4, 5.2),
    (-6.0, -3.3, 5.0), (-1.0, -3.3, 5.0), (4.0, -3.3, 5.0), (9.0, -3.3, 5.0), (14.0, -3.3, 5.0),
    (18.5, -3.6, 5.5),
    (21.5, 0.0, 5.5),
)  # fmt: skip

STATIC_POSITION_M = (5.0, -21.0, 1.5)
"""Hovering 4 m from the inner face of the y = −25 m side wall, facing it squarely."""
STATIC_WALL_DISTANCE_M = 4.0


@dataclass(frozen=True)
class Scenario:
    """A named, documented flight; ``build_trajectory(seed)`` is deterministic in the seed."""

    name: str
    description: str
    default_duration_s: float
    zero_angle_rad: float
    build_trajectory: Callable[[int], LoopTrajectory]


def _jitter(
    xyz: tuple[tuple[float, float, float], ...], seed: int, axes: tuple[float, ...] = (1, 1, 1)
) -> np.ndarray:
    """Waypoints moved by up to ±WAYPOINT_JITTER_M along the ``axes`` with weight 1."""
    rng = np.random.default_rng([seed, 0x5CE7])
    offsets = rng.uniform(-WAYPOINT_JITTER_M, WAYPOINT_JITTER_M, (len(xyz), 3))
    return np.asarray(xyz) + offsets * np.asarray(axes)


def _face_point(pts: np.ndarray, target_x: np.ndarray, target_y: np.ndarray) -> list[Waypoint]:
    yaws = np.arctan2(target_y - pts[:, 1], target_x - pts[:, 0])
    return [
        Waypoint(float(p[0]), float(p[1]), float(p[2]), float(y))
        for p, y in zip(pts, yaws, strict=True)
    ]


def _orbit(seed: int) -> LoopTrajectory:
    pts = _jitter(_ORBIT_XYZ, seed)
    zeros = np.zeros(len(pts))
    return LoopTrajectory(_face_point(pts, zeros, zeros), CRUISE_SPEED_M_S, MAX_YAW_RATE_RAD_S)


def _close_pass(seed: int) -> LoopTrajectory:
    pts = _jitter(_CLOSE_PASS_XYZ, seed, axes=(1.0, 0.0, 1.0))  # keep the stand-off
    axis_x = np.clip(pts[:, 0], -12.0, 12.0)
    return LoopTrajectory(
        _face_point(pts, axis_x, np.zeros(len(pts))), CLOSE_PASS_SPEED_M_S, MAX_YAW_RATE_RAD_S
    )


def _static(seed: int) -> LoopTrajectory:
    x, y, z = STATIC_POSITION_M
    still = Waypoint(x, y, z, -np.pi / 2.0)
    return LoopTrajectory([still, still], CRUISE_SPEED_M_S, MAX_YAW_RATE_RAD_S)


def _sprint(seed: int) -> LoopTrajectory:
    """Dashes across the open floor in front of the nose with fast yaw flips."""
    rng = np.random.default_rng([seed, 0x5921])
    xyz = np.array(
        [(24.0, -17.0, 3.5), (24.0, 0.0, 3.5), (24.0, 17.0, 3.5), (26.5, 20.5, 4.5),
         (23.0, 14.0, 6.5), (23.0, -14.0, 6.5), (26.5, -20.5, 4.5)]
    ) + rng.uniform(-WAYPOINT_JITTER_M, WAYPOINT_JITTER_M, (7, 3))  # fmt: skip
    yaws_deg = (90.0, 90.0, 270.0, 180.0, 0.0, 180.0, 90.0)
    wps = [
        Waypoint(float(p[0]), float(p[1]), float(p[2]), float(np.deg2rad(y)))
        for p, y in zip(xyz, yaws_deg, strict=True)
    ]
    return LoopTrajectory(wps, SPRINT_SPEED_M_S, SPRINT_YAW_RATE_RAD_S)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "orbit",
            "A ~90 s loop around the aircraft 2–6 m from its surfaces, 3.5–9 m high, facing it.",
            180.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _orbit,
        ),
        Scenario(
            "close-pass",
            "Along both fuselage sides ≈ 1.4 m from the skin (few features: the hard case), "
            "returning around the tail and the nose.",
            180.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _close_pass,
        ),
        Scenario(
            "static",
            "Hovering still 1.5 m up, 4 m from a flat side wall, facing it squarely "
            "(zero-angle calibration and registration checks).",
            30.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _static,
        ),
        Scenario(
            "sprint",
            "Fast dashes (up to ~4 m/s) across the open floor before the nose with ~90°/s "
            "yaw flips, like the thesis's data set.",
            120.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _sprint,
        ),
    )
}
