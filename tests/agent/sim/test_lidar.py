"""The simulated Hokuyo: geometry, per-beam timing, noise and occlusion as a user would see."""

from __future__ import annotations

import numpy as np
import pytest

from agent.sim import laser_geometry as lg
from agent.sim.samples import ScanSample
from agent.sim.scenarios import STATIC_POSITION_M
from agent.sim.servo import NOMINAL_SPEED_RAD_S
from agent.sim.simulator import HangarSimulator
from agent.sim.world import World

WALL_Y_M = -25.0


def _scans(sim: HangarSimulator, duration_s: float) -> list[ScanSample]:
    return [e for e in sim.events(duration_s) if isinstance(e, ScanSample)]


def test_laser_z_is_base_x_at_zero_theta_and_beam_zero_points_down() -> None:
    R_base_laser = lg.T_BASE_LASER_MOUNT[:3, :3] @ lg.T_mount_laser(0.0)[:3, :3]
    np.testing.assert_allclose(R_base_laser[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    down = lg.beam_directions_base(np.array([0.3]), np.array([0.0]))[0]
    np.testing.assert_allclose(down, [0.0, 0.0, -1.0], atol=1e-12)
    # The formula equals the frame chain for an arbitrary beam.
    theta, alpha = 1.1, lg.BEAM_ANGLES_RAD[900]
    chain = lg.T_BASE_LASER_MOUNT[:3, :3] @ lg.T_mount_laser(theta)[:3, :3]
    np.testing.assert_allclose(
        lg.beam_directions_base(np.array([theta]), np.array([alpha]))[0],
        chain @ [np.cos(alpha), np.sin(alpha), 0.0],
        atol=1e-12,
    )


def test_static_scenario_measures_the_wall_ahead_within_noise(static_sim: HangarSimulator) -> None:
    errors, ahead = [], []
    for scan in _scans(static_sim, 2.0):
        truth = static_sim.beam_truth(scan)
        d_base = lg.beam_directions_base(truth.theta_rad)
        R = truth.T_odom_base[:, :3, :3]
        d_odom = np.einsum("nij,nj->ni", R, d_base)
        origin = truth.T_odom_base[:, :3, 3] + R @ lg.laser_origin_base()
        ok = (-d_odom[:, 1] > np.cos(np.deg2rad(20.0))) & np.isfinite(scan.ranges)
        expected = (origin[ok, 1] - WALL_Y_M) / -d_odom[ok, 1]
        errors.append(scan.ranges[ok] - expected)
        straight = -d_odom[:, 1] > np.cos(np.deg2rad(1.0))
        ahead.append(scan.ranges[straight & np.isfinite(scan.ranges)])
    err = np.concatenate(errors)
    assert err.size > 500
    assert abs(np.median(err)) < 0.003
    assert 0.007 < np.std(err) < 0.014
    # Facing the wall squarely: the beam straight ahead reads 4 m minus the 0.1 m mount offset.
    assert STATIC_POSITION_M[1] - WALL_Y_M == 4.0
    assert 3.9 - 0.03 < np.median(np.concatenate(ahead)) < 3.9 + 0.03


def test_servo_angle_and_pose_change_within_a_scan(orbit_sim: HangarSimulator) -> None:
    scan = _scans(orbit_sim, 0.2)[3]
    truth = orbit_sim.beam_truth(scan)
    assert truth.times_s[-1] - truth.times_s[0] == pytest.approx(1080 * lg.BEAM_PERIOD_S)
    swept = truth.theta_rad[-1] - truth.theta_rad[0]
    assert abs(swept - NOMINAL_SPEED_RAD_S * 1080 * lg.BEAM_PERIOD_S) < 0.001  # ≈ 3.4°
    moved = np.linalg.norm(truth.T_odom_base[-1, :3, 3] - truth.T_odom_base[0, :3, 3])
    assert moved > 0.005  # ≈ 1.5 m/s × 19 ms


def test_returns_lie_on_the_world_surfaces(orbit_sim: HangarSimulator) -> None:
    for scan in _scans(orbit_sim, 0.3):
        t = orbit_sim.to_s(scan.stamp_ns)
        far = np.where(scan.ranges > 0.5, scan.ranges, np.inf)
        pts = orbit_sim.scan_points_odom(ScanSample(scan.stamp_ns, far))
        dist = orbit_sim.world.distance(pts, np.full(len(pts), t))
        assert np.percentile(dist, 99) < 0.05  # 10–25 mm noise, 15 mm glossy bias


def test_scan_format_ranges_limits_and_dropouts(orbit_sim: HangarSimulator) -> None:
    scans = _scans(orbit_sim, 1.0)
    assert 39 <= len(scans) <= 41
    ranges = np.stack([s.ranges for s in scans])
    assert ranges.dtype == np.float32 and ranges.shape[1] == lg.NUM_BEAMS
    finite = ranges[np.isfinite(ranges)]
    assert finite.min() >= lg.RANGE_MIN_M and finite.max() <= lg.RANGE_MAX_M
    assert 0.001 < np.isinf(ranges).mean() < 0.5
    stamps = np.array([s.stamp_ns for s in scans])
    np.testing.assert_array_equal(np.diff(stamps), 25_000_000)


def test_own_legs_occlude_some_beams_at_short_range(orbit_sim: HangarSimulator) -> None:
    ranges = np.stack([s.ranges for s in _scans(orbit_sim, 2.0)])
    short = ranges[(ranges > 0) & (ranges < 0.5)]
    assert short.size > 10
    assert np.all(short < 0.4)


def test_culled_hangar_cast_equals_brute_force(orbit_sim: HangarSimulator) -> None:
    static_world = World(groups=orbit_sim.world.groups)  # without the walker
    for t in np.linspace(0.0, 80.0, 17):
        truth = orbit_sim.lidar.beam_truth(float(t))
        R = truth.T_odom_base[:, :3, :3]
        origins = truth.T_odom_base[:, :3, 3] + R @ lg.laser_origin_base()
        dirs = np.einsum("nij,nj->ni", R, lg.beam_directions_base(truth.theta_rad))
        culled, _ = static_world.cast(origins, dirs, truth.times_s)
        brute = np.full(len(dirs), np.inf)
        for group in static_world.groups:
            ranges, _ = group.primitives.cast(origins, dirs)
            brute = np.minimum(brute, ranges)
        np.testing.assert_array_equal(culled, brute)
