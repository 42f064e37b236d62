"""A tiny independent ray caster (an axis-aligned box room) to test registration and odometry
without the full hangar simulator."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from agent.lidar.geometry import BEAM_PERIOD_NS, beam_angles_rad, beam_offsets_ns
from agent.lidar.sweeps import Scan
from shared import se3

FloatArray = npt.NDArray[np.float64]

ROOM_MIN = np.array([-4.0, -3.0, 0.0])
ROOM_MAX = np.array([6.0, 5.0, 4.0])
SCAN_PERIOD_NS = 25_000_000
SPIN_RAD_S = np.pi
T_BASE_MOUNT = se3.from_rotvec_translation([0.0, np.pi / 2, 0.0], [0.1, 0.0, -0.1])
START_NS = 1_767_225_600 * 1_000_000_000
MAX_RANGE_M = 30.0


def cast_room(
    origins: FloatArray,
    dirs: FloatArray,
    room_min: FloatArray = ROOM_MIN,
    room_max: FloatArray = ROOM_MAX,
) -> FloatArray:
    """Distance from inside the box to its walls along unit ``dirs``."""
    with np.errstate(divide="ignore"):
        t_hi = (room_max - origins) / dirs
        t_lo = (room_min - origins) / dirs
    t = np.where(dirs > 0, t_hi, np.where(dirs < 0, t_lo, np.inf))
    return np.min(t, axis=1)


def distance_to_room_edges(points: FloatArray) -> FloatArray:
    """Distance of each point to the nearest of the box's 12 edges (points near the box)."""
    d = np.minimum(np.abs(points - ROOM_MIN), np.abs(points - ROOM_MAX))
    pairs = [(0, 1), (0, 2), (1, 2)]
    return np.min(np.stack([np.hypot(d[:, a], d[:, b]) for a, b in pairs]), axis=0)


def distance_to_room_faces(points: FloatArray) -> FloatArray:
    return np.min(np.minimum(np.abs(points - ROOM_MIN), np.abs(points - ROOM_MAX)), axis=1)


def simulate_scans(
    trajectory: Callable[[FloatArray], FloatArray],
    n_scans: int,
    zero_angle_rad: float = 0.0,
    noise_m: float = 0.0,
    seed: int = 0,
    room: tuple[FloatArray, FloatArray] = (ROOM_MIN, ROOM_MAX),
) -> tuple[list[Scan], FloatArray, FloatArray]:
    """Scans of the room from a trajectory ``t_ns (M,) → T_odom_base (M,4,4)``, each beam cast from
    its own pose and servo angle. Returns scans and an encoder series (stamps, raw angle)."""
    rng = np.random.default_rng(seed)
    alpha = beam_angles_rad()
    offsets = beam_offsets_ns()
    scans = []
    for k in range(n_scans):
        t0 = START_NS + k * SCAN_PERIOD_NS
        t = t0 + offsets
        theta = SPIN_RAD_S * (t - START_NS) / 1e9 + zero_angle_rad
        dir_laser = np.stack([np.cos(alpha), np.sin(alpha), np.zeros_like(alpha)], axis=1)
        c, s = np.cos(theta), np.sin(theta)
        dir_mount = np.stack([dir_laser[:, 0], c * dir_laser[:, 1], s * dir_laser[:, 1]], axis=1)
        dir_base = dir_mount @ T_BASE_MOUNT[:3, :3].T
        T = trajectory(t)
        origins = np.einsum("mij,j->mi", T[:, :3, :3], T_BASE_MOUNT[:3, 3]) + T[:, :3, 3]
        dirs = np.einsum("mij,mj->mi", T[:, :3, :3], dir_base)
        r = cast_room(origins, dirs, *room) + rng.normal(0.0, noise_m, alpha.size)
        r[r > MAX_RANGE_M] = np.inf
        scans.append(Scan(int(t0), r.astype(np.float32), BEAM_PERIOD_NS))
    enc_t = START_NS + np.arange(0, n_scans * SCAN_PERIOD_NS + 50_000_000, 5_000_000)
    enc_raw = np.mod(SPIN_RAD_S * (enc_t - START_NS) / 1e9, 2 * np.pi)
    return scans, enc_t.astype(np.int64), enc_raw
