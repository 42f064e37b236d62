"""Leveling on the floor: the fit itself, and odometry shedding the FC's initial tilt error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import LevelingConfig, TamConfig
from agent.odometry.leveling import fit_floor, leveling_correction
from agent.odometry.tracker import LidarOdometry
from shared import se3
from tests.agent.odometry.room import START_NS, T_BASE_MOUNT, simulate_scans

FC_TILT_ERROR_RAD = np.deg2rad(0.3)
DRONE_XYZ = np.array([0.5, 0.3, 1.4])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def test_floor_normal_from_noisy_cluttered_points() -> None:
    rng = np.random.default_rng(4)
    tilt = se3.from_rotvec_translation([np.deg2rad(0.4), np.deg2rad(-0.2), 0.0], [0, 0, 0])
    floor = np.column_stack([rng.uniform(-10, 10, (5000, 2)), rng.normal(0, 0.01, 5000)])
    clutter = rng.uniform([-10, -10, 0.3], [10, 10, 1.0], (1500, 3))  # boxes, a cart
    points = se3.transform_points(tilt, np.vstack([floor, clutter]))
    plane = fit_floor(points, DRONE_XYZ + np.array([0, 0, 3.0]), LevelingConfig())
    assert plane is not None
    assert _angle_deg(plane.normal, tilt[:3, 2]) < 0.01
    C = leveling_correction(plane.normal, DRONE_XYZ)
    assert _angle_deg(C[:3, :3] @ plane.normal, np.array([0, 0, 1.0])) < 1e-9
    np.testing.assert_allclose(se3.transform_points(C, DRONE_XYZ[None])[0], DRONE_XYZ)
    level = plane.moved(C)
    np.testing.assert_allclose(level.normal, [0, 0, 1], atol=1e-12)
    on_floor = se3.transform_points(C, se3.transform_points(tilt, floor[:5]))
    np.testing.assert_allclose(on_floor @ level.normal + level.offset_m, floor[:5, 2], atol=0.02)


def _nose_heading_rad(R_odom_base: np.ndarray) -> float:
    return float(np.arctan2(R_odom_base[1, 0], R_odom_base[0, 0]))


def test_leveling_keeps_the_nose_heading_of_a_pitched_drone() -> None:
    # Accelerating: pitched 3.6° nose down, heading 30°. The FC's attitude error is a 0.3° roll of
    # the body (what a gravity-aided filter gets wrong), which leaves the nose where it is.
    R_true = Rotation.from_euler("ZYX", [30.0, 3.6, 0.0], degrees=True).as_matrix()
    R_fc = R_true @ Rotation.from_euler("x", 0.3, degrees=True).as_matrix()
    normal_seen = R_fc @ R_true.T @ np.array([0.0, 0.0, 1.0])  # the floor, in the FC's world
    C = leveling_correction(normal_seen, DRONE_XYZ, R_fc)
    R_level = C[:3, :3] @ R_fc
    assert _angle_deg(C[:3, :3] @ normal_seen, np.array([0, 0, 1.0])) < 1e-9
    assert abs(_nose_heading_rad(R_level) - _nose_heading_rad(R_true)) < 1e-9
    np.testing.assert_allclose(R_level, R_true, atol=1e-9)
    np.testing.assert_allclose(se3.transform_points(C, DRONE_XYZ[None])[0], DRONE_XYZ)
    # The shortest arc alone turns the nose by ~tilt·sin(pitch) = 0.019°: what the above catches.
    arc = leveling_correction(normal_seen, DRONE_XYZ)[:3, :3] @ R_fc
    turned_deg = np.degrees(_nose_heading_rad(arc) - _nose_heading_rad(R_true))
    assert abs(turned_deg) > 0.015


def test_no_floor_when_too_few_points_or_too_steep() -> None:
    rng = np.random.default_rng(5)
    few = np.column_stack([rng.uniform(-5, 5, (100, 2)), np.zeros(100)])
    assert fit_floor(few, DRONE_XYZ, LevelingConfig()) is None
    ramp = np.column_stack([rng.uniform(-5, 5, (4000, 2)), np.zeros(4000)])
    ramp[:, 2] = 0.1 * ramp[:, 0]  # 5.7°: a ramp, not the floor
    assert fit_floor(ramp, DRONE_XYZ + np.array([0, 0, 2.0]), LevelingConfig()) is None


def _truth(t_ns: np.ndarray) -> np.ndarray:
    dt = (np.asarray(t_ns, dtype=np.float64) - START_NS) / 1e9
    rotvec = np.zeros((dt.size, 3))
    rotvec[:, 2] = 0.2 + np.deg2rad(10.0) * dt
    return se3.from_rotvec_translation(rotvec, DRONE_XYZ + dt[:, None] * [0.3, -0.15, 0.05])


@pytest.mark.parametrize("leveling", [True, False])
def test_odometry_sheds_the_fcs_initial_tilt(leveling: bool) -> None:
    scans, enc_t, enc_raw = simulate_scans(_truth, 130, noise_m=0.005, seed=3)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig(leveling=LevelingConfig(enabled=leveling, floor_constraint=leveling))
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 3_500_000_000, 10_000_000)
    T_tilt = se3.from_rotvec_translation([FC_TILT_ERROR_RAD, 0, 0], [0, 0, 0])
    odom.ro.append(ro_t, se3.compose(T_tilt, _truth(ro_t)))  # the FC's world is tilted 0.3°
    for sweep in (s for scan in scans for s in assembler.add_scan(scan)):
        odom.process(sweep)
    knots = np.array([c.t1_ns for c in odom.corrections])
    T_est, T_true = odom.corrected_poses(knots), _truth(knots)
    up_err_deg = [_angle_deg(e[:3, 2], t[:3, 2]) for e, t in zip(T_est, T_true, strict=True)]
    if leveling:
        assert max(up_err_deg) < 0.03
    else:  # without it the FC's tilt stays in the frame: the test can fail
        assert min(up_err_deg) > 0.25


def _take_off(t_ns: np.ndarray) -> np.ndarray:
    """On the floor (base 0.2 m up) for the first sweep, then climbing at 0.8 m/s."""
    dt = (np.asarray(t_ns, dtype=np.float64) - START_NS) / 1e9
    z = 0.2 + 0.8 * np.clip(dt - 1.1, 0.0, None)
    xyz = np.column_stack([0.5 + 0.0 * dt, 0.3 + 0.0 * dt, z])
    return se3.from_rotvec_translation(np.column_stack([0 * dt, 0 * dt, 0.2 + 0 * dt]), xyz)


def test_a_floor_first_seen_after_take_off_becomes_the_target_without_a_jump() -> None:
    scans, enc_t, enc_raw = simulate_scans(_take_off, 130, noise_m=0.005, seed=6)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig()
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 3_500_000_000, 10_000_000)
    odom.ro.append(ro_t, _take_off(ro_t))
    sweeps = [s for scan in scans for s in assembler.add_scan(scan)]
    odom.process(sweeps[0])
    assert odom.floor is None  # standing on it: nothing below the drone to fit
    np.testing.assert_allclose(odom.corrections[0].C_start, np.eye(4))  # FC attitude kept
    for sweep in sweeps[1:]:
        odom.process(sweep)
    assert odom.floor is not None
    assert _angle_deg(odom.floor.normal, np.array([0, 0, 1.0])) < 0.05
    assert abs(odom.floor.offset_m) < 0.01  # the room's floor is z = 0
