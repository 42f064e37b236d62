"""The out-and-back corridor flight: down a 75 m corridor where, mid-way, both end walls are
beyond the laser's 30 m and nothing fixes x, and back onto the first keyframes."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import TamConfig
from agent.odometry.tracker import LidarOdometry, RecentSmoothing
from shared import se3
from tests.agent.odometry.room import START_NS, T_BASE_MOUNT, simulate_scans

CORRIDOR = (np.array([-35.0, -2.0, 0.0]), np.array([40.0, 2.0, 4.0]))
OUT_AND_BACK_S = 9.0
BLIND_FROM_S = 7.5
"""From here to ``2·OUT_AND_BACK_S − BLIND_FROM_S`` both end walls are out of range."""


def corridor_truth(t_ns: np.ndarray) -> np.ndarray:
    """From 8 m off the end wall 24 m down the corridor and back, yawing a little."""
    dt = (np.asarray(t_ns, dtype=np.float64) - START_NS) / 1e9
    x = -27.0 + 24.0 * (1.0 - np.cos(np.pi * dt / OUT_AND_BACK_S)) / 2.0
    rotvec = np.zeros((dt.size, 3))
    rotvec[:, 2] = 0.05 * np.sin(dt)
    return se3.from_rotvec_translation(
        rotvec, np.column_stack([x, np.full_like(x, 0.3), np.full_like(x, 2.0)])
    )


def drift_in_the_blind_x_m(t_s: np.ndarray) -> np.ndarray:
    """RO's x error when its velocity error jumps to 1.5 cm/s once nothing fixes x: a drift no
    rate measured before can predict."""
    return 0.015 * np.maximum(np.asarray(t_s) - BLIND_FROM_S, 0.0)


def fly_the_corridor(
    config: TamConfig,
    ro_drift_x_m: Callable[[np.ndarray], np.ndarray] = drift_in_the_blind_x_m,
    keep_all: bool = True,
    smooth_every: int = 0,
) -> tuple[LidarOdometry, np.ndarray, list[RecentSmoothing]]:
    """The odometry after the flight with RO off by ``ro_drift_x_m(t_s)`` in x, its knot stamps
    and the live re-solves made every ``smooth_every`` sweeps (none: 0)."""
    n_scans = int(2 * OUT_AND_BACK_S * 40) + 10
    scans, enc_t, enc_raw = simulate_scans(
        corridor_truth, n_scans, noise_m=0.005, seed=5, room=CORRIDOR
    )
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    odom = LidarOdometry(config, keep_all_corrections=keep_all)
    ro_t = START_NS + np.arange(0, int((2 * OUT_AND_BACK_S + 1) * 1e9), 10_000_000)
    drift = np.zeros((ro_t.size, 4, 4))
    drift[:] = np.eye(4)
    drift[:, 0, 3] = ro_drift_x_m((ro_t - START_NS) / 1e9)
    odom.ro.append(ro_t, se3.compose(drift, corridor_truth(ro_t)))
    runs: list[RecentSmoothing] = []
    processed = 0
    for sweep in (s for scan in scans for s in assembler.add_scan(scan)):
        if odom.ready_for(sweep):
            odom.process(sweep)
            processed += 1
            if smooth_every and processed % smooth_every == 0:
                run = odom.smooth_recent()
                if run is not None:
                    runs.append(run)
    return odom, np.array([c.t1_ns for c in odom.corrections]), runs


def x_error_m(odom: LidarOdometry, knots_ns: np.ndarray) -> np.ndarray:
    """|x error| of the odometry's corrected poses at ``knots_ns``."""
    return np.abs(odom.corrected_poses(knots_ns)[:, 0, 3] - corridor_truth(knots_ns)[:, 0, 3])
