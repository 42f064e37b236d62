"""Flights of the simulator's flight controller without the laser: its poses and the truth, with
the truth plus white pose noise standing in for LiDAR odometry (fast: no odometry is run)."""

from __future__ import annotations

import math

import numpy as np

from agent.calibration.hand_eye import Windows
from agent.calibration.windows import pose_windows, track, window_edges
from agent.offline.log_data import PoseSeries
from agent.sim.flight_controller import FcNoise
from agent.sim.samples import FcSample, GroundTruthSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator

LASER_ORIGIN_BASE = np.array([0.1, 0.0, 0.1])
LIDAR_POSE_NOISE_M = 0.0015
"""White position noise of the stand-in LiDAR odometry (what the estimator measures on the
simulator's real odometry: 1–2 mm)."""
SETTLE_S = 2.0


def fc_flight(
    scenario: str, seed: int, duration_s: float, bias_scale: float
) -> tuple[PoseSeries, PoseSeries]:
    """The FC's poses (RO) and the truth of ``duration_s`` of ``scenario``."""
    sim = HangarSimulator(
        SCENARIOS[scenario], seed, fc_noise=FcNoise().with_velocity_bias_scale(bias_scale)
    )
    fc_t, fc_T, gt_t, gt_T = [], [], [], []
    for event in sim.events(duration_s, include_scans=False):
        if isinstance(event, FcSample):
            fc_t.append(event.stamp_ns)
            fc_T.append(event.T_odom_base_ro)
        elif isinstance(event, GroundTruthSample):
            gt_t.append(event.stamp_ns)
            gt_T.append(event.T_odom_base_true)
    return (
        PoseSeries(np.asarray(fc_t, dtype=np.int64), np.stack(fc_T)),
        PoseSeries(np.asarray(gt_t, dtype=np.int64), np.stack(gt_T)),
    )


def flight_windows(
    scenario: str, seed: int, duration_s: float, bias_scale: float, epsilon_rad: float = 0.0
) -> Windows:
    """1 s windows of a flight, FC against the stand-in LiDAR tracking a body frame turned by
    ``epsilon_rad`` about its z axis (what a zero angle that far off does): the FC's
    displacements are then the LiDAR's turned by ``epsilon_rad``."""
    fc, truth = fc_flight(scenario, seed, duration_s, bias_scale)
    edges = window_edges(int(fc.stamps_ns[0]) + round(SETTLE_S * 1e9), int(fc.stamps_ns[-1]))
    lidar_T = track(truth).at(edges)
    noise = np.random.default_rng([seed, 0x11DA]).normal(0.0, LIDAR_POSE_NOISE_M, (edges.size, 2))
    lidar_T[:, :2, 3] += noise
    if epsilon_rad:
        c, s = math.cos(epsilon_rad), math.sin(epsilon_rad)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        lidar_T[:, :3, :3] = lidar_T[:, :3, :3] @ turn
    return pose_windows(fc, LASER_ORIGIN_BASE, edges, lidar_T)
