from __future__ import annotations

import numpy as np
import pytest

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import MappingConfig, TamConfig
from agent.odometry.tracker import LidarOdometry
from shared import se3
from tests.agent.odometry.room import START_NS, T_BASE_MOUNT, simulate_scans

VELOCITY_M_S = np.array([0.3, -0.15, 0.05])
YAW_RATE_RAD_S = np.deg2rad(10.0)
RO_DRIFT_M_S = np.array([0.05, 0.04, -0.02])
RO_YAW_DRIFT_RAD_S = np.deg2rad(1.0)


def truth(t_ns: np.ndarray) -> np.ndarray:
    dt = (np.asarray(t_ns, dtype=np.float64) - START_NS) / 1e9
    rotvec = np.zeros((dt.size, 3))
    rotvec[:, 2] = 0.2 + YAW_RATE_RAD_S * dt
    return se3.from_rotvec_translation(
        rotvec, np.array([0.5, 0.3, 1.4]) + dt[:, None] * VELOCITY_M_S
    )


def ro(t_ns: np.ndarray, drift_from_ns: int) -> np.ndarray:
    """Truth until ``drift_from_ns``, then a growing position and yaw error (a drifting FC)."""
    dt = np.maximum(0.0, (np.asarray(t_ns, dtype=np.float64) - drift_from_ns) / 1e9)
    err_rotvec = np.zeros((dt.size, 3))
    err_rotvec[:, 2] = RO_YAW_DRIFT_RAD_S * dt
    T_err = se3.from_rotvec_translation(err_rotvec, dt[:, None] * RO_DRIFT_M_S)
    return se3.compose(T_err, truth(t_ns))


@pytest.mark.parametrize("mapping", [False, True])
def test_known_motion_between_sweeps_is_recovered(mapping: bool) -> None:
    """RO drifts 5 cm/s and 1°/s; TAM's motion between two sweeps is right to < 1 cm / 0.1°."""
    scans, enc_t, enc_raw = simulate_scans(truth, 130, noise_m=0.005, seed=3)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig(mapping=MappingConfig(enabled=mapping))
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    sweeps = [s for scan in scans for s in assembler.add_scan(scan)]
    assert len(sweeps) == 3
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 3_500_000_000, 10_000_000)
    odom.ro.append(ro_t, ro(ro_t, drift_from_ns=START_NS))
    for sweep in sweeps:
        odom.process(sweep)
    k1, k2 = odom.corrections[1].t1_ns, odom.corrections[2].t1_ns
    knots = np.array([k1, k2])
    motion_true = se3.relative(*truth(knots))
    motion_tam = se3.relative(*odom.corrected_poses(knots))
    motion_ro = se3.relative(*ro(knots, START_NS))
    err = se3.relative(motion_true, motion_tam)
    err_ro = se3.relative(motion_true, motion_ro)
    assert np.linalg.norm(err_ro[:3, 3]) > 0.04  # RO really is off: the test can fail
    assert np.linalg.norm(err[:3, 3]) < 0.01
    assert np.rad2deg(se3.rotation_angle_rad(err)) < 0.1
    # 100 Hz output: a pose between the knots moves with the truth too
    mid = np.array([k1, (k1 + k2) // 2])
    err_mid = se3.relative(se3.relative(*truth(mid)), se3.relative(*odom.corrected_poses(mid)))
    assert np.linalg.norm(err_mid[:3, 3]) < 0.01


def _frame_error_after_three_sweeps(config: TamConfig) -> tuple[float, float]:
    """Position (m) and rotation (°) error of the corrected pose against the truth at the third
    sweep's knot, RO drifting from the first beam on."""
    scans, enc_t, enc_raw = simulate_scans(truth, 130, noise_m=0.005, seed=3)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    sweeps = [s for scan in scans for s in assembler.add_scan(scan)]
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 3_500_000_000, 10_000_000)
    odom.ro.append(ro_t, ro(ro_t, drift_from_ns=sweeps[0].t0_ns))
    for sweep in sweeps:
        odom.process(sweep)
    knot = np.array([odom.corrections[-1].t1_ns])
    err = se3.relative(truth(knot)[0], odom.corrected_poses(knot)[0])
    return float(np.linalg.norm(err[:3, 3])), float(np.rad2deg(se3.rotation_angle_rad(err)))


def test_first_sweep_does_not_bake_ro_drift_into_the_frame() -> None:
    """Deskewed with RO alone, the first sweep carries RO's drift over it into the map and every
    later pose; re-deskewed at the rate the third sweep measures, it does not (three sweeps
    here: the default waits for the fifth)."""
    off = TamConfig.model_validate({"matching": {"redeskew_first_sweep": False}})
    on = TamConfig.model_validate(
        {"matching": {"redeskew_first_sweep": True, "redeskew_rate_sweeps": 1}}
    )
    pos_off, rot_off = _frame_error_after_three_sweeps(off)
    pos_on, rot_on = _frame_error_after_three_sweeps(on)
    assert rot_off > 0.3  # half a sweep of 1°/s RO yaw drift: the test can fail
    assert rot_on < 0.3 * rot_off
    assert pos_on < 0.5 * pos_off


def test_a_first_sweep_of_a_few_scans_does_not_seed_the_map() -> None:
    """A log or flight that starts mid-sweep begins with a sliver of a half turn: too narrow a
    wedge to fix the frame, so the odometry waits for the next sweep; only the first is judged."""
    import dataclasses

    scans, enc_t, enc_raw = simulate_scans(truth, 130, noise_m=0.005, seed=3)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig()
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    sweeps = [s for scan in scans for s in assembler.add_scan(scan)]
    sliver = dataclasses.replace(sweeps[0], theta_rad=sweeps[0].theta_rad[:5])
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 3_500_000_000, 10_000_000)
    odom.ro.append(ro_t, truth(ro_t))
    assert odom.seeds_badly(sliver) and not odom.seeds_badly(sweeps[0])
    loose = LidarOdometry(TamConfig.model_validate({"matching": {"min_first_sweep_fraction": 0}}))
    assert not loose.seeds_badly(sliver)
    odom.process(sweeps[0])
    assert not odom.seeds_badly(sliver)  # later sweeps are never skipped
