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
HOVER_HEADING_SIGMA_RAD = float(np.deg2rad(1.0))
"""How square to the wall a pilot holds the nose in the static hover (1σ): the wall method's
own assumption (:data:`agent.calibration.wall.NOSE_SQUARE_SIGMA_RAD`)."""


CALIBRATION_CENTRE_M = (12.0, -12.0, 3.5)
"""Open floor ahead of the right wing, beside the forward work stand: the fuselage's nose, the
stand and its stairs, a tool cart, the wing's leading edge, the side wall's columns and the door
frame are all within 15 m, so the LiDAR odometry is well constrained in every direction."""
CALIBRATION_HEADING_RAD = float(np.pi / 2.0)
"""Nose towards the fuselage (+y), held for the whole manoeuvre."""
CALIBRATION_LEG_M = 4.0
CALIBRATION_LEG_S = 2.0
"""Each leg rest to rest in 2 s, accelerating then braking at up to 4.5 m/s² (25° of tilt:
ArduPilot Loiter allows 5 m/s², PX4 position mode needs MPC_ACC_HOR raised to 4.5) and peaking
near 3.7 m/s at mid-leg. The zero angle shows in how the FC's and the LiDAR's displacements
differ *across* each leg, with a sign that flips at each reversal, while the FC's velocity bias
does not flip. The bias wanders, so what separates the two is how hard the drone reverses — the
information grows with the squared acceleration over the bias's diffusion — not the distance
flown: with an FC four times the simulator's default this is what brings 2σ under 0.1° in
about a minute."""
CALIBRATION_LEGS = 16
"""Legs per direction (along the nose, then across it): 2 × 16 × 2 s plus two ≈ 2.5 s
transitions ≈ 69 s."""
CALIBRATION_TRANSITION_SLOWDOWN = 1.5
"""The two diagonal moves between the along and the across legs take this much longer than a
leg of their length would, so braking along one axis and accelerating along the other do not
add up at the corner."""
CALIBRATION_JERK_FRACTION = 0.3
"""The acceleration reverses over 30 % of a leg (0.6 s: ≈ 12 m/s³ of jerk) at its middle."""
_LEG_SAMPLES = 10
"""Spline knots per leg (every 0.2 s)."""

DEFAULT_HEADING_SIGMA_RAD = 0.0


@dataclass(frozen=True)
class Scenario:
    """A named, documented flight; ``trajectory(seed)`` is deterministic in the seed.

    ``heading_sigma_rad``: the σ of a seeded error in the heading the scenario holds (a pilot's
    hand; 0: exactly as built).
    """

    name: str
    description: str
    default_duration_s: float
    zero_angle_rad: float
    build_trajectory: Callable[[int], LoopTrajectory]
    heading_sigma_rad: float = DEFAULT_HEADING_SIGMA_RAD

    def heading_error_rad(self, seed: int) -> float:
        """How far (rad) the flown heading is off the built one for ``seed``."""
        if self.heading_sigma_rad == 0.0:
            return 0.0
        return float(np.random.default_rng([seed, 0x4EAD]).normal(0.0, self.heading_sigma_rad))

    def trajectory(self, seed: int) -> LoopTrajectory:
        """The flight for ``seed``, its heading off by :meth:`heading_error_rad`."""
        built = self.build_trajectory(seed)
        error = self.heading_error_rad(seed)
        return built.turned(error) if error else built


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


def _rest_to_rest(u: np.ndarray) -> np.ndarray:
    """Fraction of a leg covered at time fraction ``u``: constant acceleration, then the same
    braking, at rest at both ends; the switch between them ramps over
    :data:`CALIBRATION_JERK_FRACTION` of the leg, as a drone's jerk limit makes it."""
    fine = np.linspace(0.0, 1.0, 2001)
    accel = np.clip((0.5 - fine) / (CALIBRATION_JERK_FRACTION / 2.0), -1.0, 1.0)
    step = fine[1] - fine[0]
    velocity = np.concatenate([[0.0], np.cumsum((accel[1:] + accel[:-1]) / 2.0) * step])
    position = np.concatenate([[0.0], np.cumsum((velocity[1:] + velocity[:-1]) / 2.0) * step])
    return np.asarray(np.interp(u, fine, position / position[-1]))


def _calibration(seed: int) -> LoopTrajectory:
    """Back and forth along the nose, then across it, heading held (see CALIBRATION_*)."""
    rng = np.random.default_rng([seed, 0xCA11])
    centre = np.asarray(CALIBRATION_CENTRE_M) + rng.uniform(
        -WAYPOINT_JITTER_M, WAYPOINT_JITTER_M, 3
    )
    yaw = CALIBRATION_HEADING_RAD
    nose = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    half = CALIBRATION_LEG_M / 2.0
    ends: list[np.ndarray] = []
    for axis in (nose, side):
        for k in range(CALIBRATION_LEGS + 1):
            ends.append(centre + (-half if k % 2 == 0 else half) * axis)
    ends = [e + rng.uniform(-WAYPOINT_JITTER_M, WAYPOINT_JITTER_M, 3) * (1, 1, 0.4) for e in ends]
    points: list[np.ndarray] = []
    times: list[float] = []
    t = 0.0
    u = np.arange(_LEG_SAMPLES) / _LEG_SAMPLES
    corners = {CALIBRATION_LEGS, 2 * CALIBRATION_LEGS + 1}  # the moves between the two axes
    for i, (a, b) in enumerate(zip(ends, ends[1:] + ends[:1], strict=True)):
        leg_s = CALIBRATION_LEG_S * np.sqrt(np.linalg.norm(b - a) / CALIBRATION_LEG_M)
        leg_s *= CALIBRATION_TRANSITION_SLOWDOWN if i in corners else 1.0
        points.extend(a + _rest_to_rest(u)[:, None] * (b - a))
        times.extend(t + u * leg_s)
        t += float(leg_s)
    wps = [Waypoint(float(p[0]), float(p[1]), float(p[2]), yaw) for p in points]
    return LoopTrajectory(wps, CRUISE_SPEED_M_S, MAX_YAW_RATE_RAD_S, times_s=[*times, t])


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
            "Hovering still 1.5 m up, 4 m from a flat side wall, nose square to it as a pilot "
            "holds it (±1°; zero-angle wall calibration and registration checks).",
            30.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _static,
            heading_sigma_rad=HOVER_HEADING_SIGMA_RAD,
        ),
        Scenario(
            "calibration",
            "The zero-angle calibration manoeuvre (~70 s, heading held): 16 brisk 4 m legs "
            "back and forth along the nose, reversing every 2 s, then 16 across it.",
            72.0,
            DEFAULT_ZERO_ANGLE_RAD,
            _calibration,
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
