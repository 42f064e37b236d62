"""Interpolation error budget of tagging on the simulated orbit flight (ground-truth poses).

The issue's budget is 3 cm / 0.3° for the camera pose of interpolated tags; the odometry's own
error takes most of it (bench/tagging.py measures the whole chain). Interpolating 50 Hz poses must
cost at most a tenth of it.
"""

from __future__ import annotations

import numpy as np

from agent.sim.simulator import HangarSimulator
from shared import camera, se3, tagging
from shared.timeutil import NS_PER_S

POSE_PERIOD_NS = 20_000_000
"""/tam/pose at 50 Hz."""
INTERPOLATION_BUDGET_M = 0.003
INTERPOLATION_BUDGET_DEG = 0.03
N_EXPOSURES = 300


def test_interpolating_50_hz_poses_stays_within_a_tenth_of_the_budget(
    orbit_sim: HangarSimulator,
) -> None:
    trajectory = orbit_sim.trajectory
    T_base_camera = camera.camera_mount()
    stamps = orbit_sim.start_ns + np.arange(0, round(trajectory.period_s * 50)) * POSE_PERIOD_NS
    position, R = trajectory.poses((stamps - orbit_sim.start_ns) / NS_PER_S)
    T_odom_base = se3.from_rotation_translation(R, position)
    rng = np.random.default_rng(8)
    exposures = rng.integers(int(stamps[0]), int(stamps[-1]), N_EXPOSURES)
    true_position, true_R = trajectory.poses((exposures - orbit_sim.start_ns) / NS_PER_S)
    truth = se3.compose(se3.from_rotation_translation(true_R, true_position), T_base_camera)
    tags = [tagging.tag_image(stamps, T_odom_base, int(e), T_base_camera) for e in exposures]
    assert all(t.quality == tagging.INTERPOLATED for t in tags)
    assert all(t.gap_s is not None and t.gap_s <= 0.02 + 1e-9 for t in tags)
    estimated = np.stack([t.T_odom_camera for t in tags])  # type: ignore[misc]
    delta = se3.relative(truth, estimated)
    position_error_m = np.linalg.norm(delta[:, :3, 3], axis=1)
    rotation_error_deg = np.degrees(se3.rotation_angle_rad(delta))
    assert position_error_m.max() < INTERPOLATION_BUDGET_M
    assert rotation_error_deg.max() < INTERPOLATION_BUDGET_DEG
