"""The gyro track: integration, bias fit, coverage; and the first sweep's yaw rate from it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.odometry.config import TamConfig
from agent.odometry.gyro import GyroTrack
from agent.offline.log_data import RawLogData, load_raw_log
from agent.offline.process import process_log
from agent.sim.runner import write_sim_log
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared.timeutil import NS_PER_S

T0 = 1_800_000_000 * NS_PER_S
RATE_HZ = 100


def _track(rates: np.ndarray, seconds: float) -> tuple[GyroTrack, np.ndarray]:
    stamps = T0 + np.arange(round(seconds * RATE_HZ) + 1, dtype=np.int64) * (NS_PER_S // RATE_HZ)
    track = GyroTrack()
    track.append(stamps, np.broadcast_to(rates, (stamps.size, 3)))
    return track, stamps


def test_a_constant_rate_integrates_to_its_angle_and_the_bias_comes_off() -> None:
    track, _ = _track(np.array([0.0, 0.0, 0.5]), 2.0)
    R = track.rotation(T0, T0 + NS_PER_S)
    np.testing.assert_allclose(Rotation.from_matrix(R).as_rotvec(), [0, 0, 0.5], atol=1e-12)
    half = track.rotation(T0 + 2_500_000, T0 + 502_500_000, np.array([0.0, 0.0, 0.1]))
    np.testing.assert_allclose(Rotation.from_matrix(half).as_rotvec(), [0, 0, 0.2], atol=1e-12)


def test_the_bias_is_fitted_to_known_orientations_while_the_body_turns() -> None:
    bias = np.array([4e-4, -3e-4, 5e-4])
    stamps = T0 + np.arange(401, dtype=np.int64) * (NS_PER_S // RATE_HZ)
    t_s = (stamps - T0) / NS_PER_S
    true_rates = np.stack([0.2 * np.sin(t_s), 0.1 * np.cos(2 * t_s), 0.3 + 0 * t_s], axis=1)
    track = GyroTrack()
    track.append(stamps, true_rates + bias)
    R_truth = GyroTrack()
    R_truth.append(stamps, true_rates)
    R_a = Rotation.from_rotvec([0.1, 0.0, 1.0]).as_matrix()
    R_b = R_a @ R_truth.rotation(int(stamps[50]), int(stamps[350]))
    fitted = track.bias(R_a, R_b, int(stamps[50]), int(stamps[350]))
    assert fitted is not None
    np.testing.assert_allclose(fitted, bias, atol=2e-6)
    assert track.bias(R_a, R_a @ Rotation.from_rotvec([0, 0, 1.0]).as_matrix(),
                      int(stamps[50]), int(stamps[350])) is None  # fmt: skip


def test_coverage_needs_both_ends_and_no_gap() -> None:
    track, stamps = _track(np.zeros(3), 1.0)
    assert track.covers(int(stamps[1]), int(stamps[-2]))
    assert not track.covers(int(stamps[0]) - 1, int(stamps[-1]))
    assert not track.covers(int(stamps[0]), int(stamps[-1]) + 1)
    gappy = GyroTrack()
    gappy.append(np.delete(stamps, np.arange(20, 30)), np.zeros((stamps.size - 10, 3)))
    assert not gappy.covers(int(stamps[1]), int(stamps[-2]))
    gappy.append([int(stamps[-1]) - 1, int(stamps[-1]) + 5], [[np.nan, 0, 0], [0, 0, 0]])
    assert len(gappy) == stamps.size - 10 + 1  # the stale and the NaN sample are refused


GYRO_OFF = TamConfig.model_validate(
    {"matching": {"first_sweep_gyro": False, "gyro_heading_weight": 0.0}}
)
"""Neither the first sweep's yaw nor the heading blend from the gyro."""


@pytest.fixture(scope="module")
def seed10(tmp_path_factory: pytest.TempPathFactory) -> RawLogData:
    """A seed whose flight controller's heading wanders most in the first second."""
    path = tmp_path_factory.mktemp("gyro") / "orbit-10.mcap"
    write_sim_log("orbit", 10.0, 10, path, progress=False)
    return load_raw_log(path)


def _frame_yaw_deg(data: RawLogData, config: TamConfig) -> float:
    """Mean heading error of the corrected trajectory against the truth after 3 s."""
    result = process_log(data, config)
    sim = HangarSimulator(SCENARIOS["orbit"], 10)
    stamps, T = result.trajectory.stamps_ns, result.trajectory.T
    later = stamps >= stamps[0] + 3 * NS_PER_S
    _, R_true = sim.trajectory.poses((stamps[later] - sim.start_ns) / NS_PER_S)
    R_err = T[later, :3, :3] @ np.transpose(R_true, (0, 2, 1))
    return float(np.degrees(Rotation.from_matrix(R_err).as_rotvec()[:, 2].mean()))


def test_the_gyro_sets_the_frames_heading_better_than_the_later_sweeps_rate(
    seed10: RawLogData,
) -> None:
    assert len(seed10.imu_stamps_ns) > 900  # the simulator logs /imu/data at 100 Hz
    with_gyro = _frame_yaw_deg(seed10, TamConfig())
    without = _frame_yaw_deg(
        seed10, TamConfig.model_validate({"matching": {"first_sweep_gyro": False}})
    )
    assert abs(without) > 0.03  # RO's wander over the first sweep, kept by the mean rate
    assert abs(with_gyro) < 0.5 * abs(without)


def test_without_an_imu_the_later_sweeps_rate_is_used(seed10: RawLogData) -> None:
    no_imu = RawLogData(**{**{f: getattr(seed10, f) for f in RawLogData.__slots__},
                           "imu_stamps_ns": np.empty(0, np.int64),
                           "gyro_rad_s": np.empty((0, 3))})  # fmt: skip
    np.testing.assert_array_equal(
        process_log(no_imu, TamConfig()).trajectory.T, process_log(seed10, GYRO_OFF).trajectory.T
    )


@pytest.mark.parametrize("garble", ["sign", "degrees"])
def test_a_gyro_in_another_convention_is_refused(
    seed10: RawLogData, garble: str, caplog: pytest.LogCaptureFixture
) -> None:
    """An IMU in FRD (or in deg/s) must not bend the frame: the bias check refuses it."""
    gyro = -seed10.gyro_rad_s if garble == "sign" else np.degrees(seed10.gyro_rad_s)
    garbled = RawLogData(**{**{f: getattr(seed10, f) for f in RawLogData.__slots__},
                            "gyro_rad_s": gyro})  # fmt: skip
    np.testing.assert_array_equal(
        process_log(garbled, TamConfig()).trajectory.T, process_log(seed10, GYRO_OFF).trajectory.T
    )
    assert "the gyro disagrees with the odometry" in caplog.text
    assert "the gyro's turn disagrees with RO's" in caplog.text  # the heading blend's check
