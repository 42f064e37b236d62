"""The IMU's gyro in the odometry: the track keeps only usable samples; without a gyro the
odometry is exactly the gyro-less one; a gyro in another convention (FRD, deg/s) is refused
rather than bending the frame."""

from __future__ import annotations

import numpy as np
import pytest

from agent.odometry.config import TamConfig
from agent.odometry.gyro import GyroTrack
from agent.offline.log_data import RawLogData, load_raw_log
from agent.offline.process import process_log
from agent.sim.runner import write_sim_log
from shared.timeutil import NS_PER_S

T0 = 1_800_000_000 * NS_PER_S
PERIOD_NS = NS_PER_S // 100
GYRO_OFF = TamConfig.model_validate({"matching": {"gyro_heading_weight": 0.0}})
"""No heading blend from the gyro: what a drone without an IMU flies."""


def test_the_track_keeps_increasing_finite_samples_and_forgets_old_ones() -> None:
    stamps = T0 + np.arange(101, dtype=np.int64) * PERIOD_NS
    track = GyroTrack()
    track.append(stamps, np.zeros((stamps.size, 3)))
    track.append([int(stamps[-1]) - 1, int(stamps[-1]) + 5], [[0, 0, 0], [np.nan, 0, 0]])
    assert len(track) == stamps.size  # the stale and the NaN sample are refused
    t, _ = track.samples(int(stamps[10]) + 1, int(stamps[20]), after=True)
    np.testing.assert_array_equal(t, stamps[10:22])  # from the one holding at t0, one past t1
    track.drop_before(int(stamps[50]) + 1)
    assert len(track) == stamps.size - 50


@pytest.fixture(scope="module")
def orbit10(tmp_path_factory: pytest.TempPathFactory) -> RawLogData:
    path = tmp_path_factory.mktemp("gyro") / "orbit-10.mcap"
    write_sim_log("orbit", 10.0, 10, path, progress=False)
    return load_raw_log(path)


def _with(data: RawLogData, **fields: object) -> RawLogData:
    return RawLogData(**{**{f: getattr(data, f) for f in RawLogData.__slots__}, **fields})


def test_without_an_imu_the_odometry_is_the_gyro_less_one(orbit10: RawLogData) -> None:
    assert len(orbit10.imu_stamps_ns) > 900  # the simulator logs /imu/data at 100 Hz
    no_imu = _with(orbit10, imu_stamps_ns=np.empty(0, np.int64), gyro_rad_s=np.empty((0, 3)))
    np.testing.assert_array_equal(
        process_log(no_imu, TamConfig()).trajectory.T, process_log(orbit10, GYRO_OFF).trajectory.T
    )
    with_gyro = process_log(orbit10, TamConfig()).trajectory.T
    assert np.abs(with_gyro - process_log(orbit10, GYRO_OFF).trajectory.T).max() > 1e-5


@pytest.mark.parametrize("garble", ["sign", "degrees"])
def test_a_gyro_in_another_convention_is_refused(
    orbit10: RawLogData, garble: str, caplog: pytest.LogCaptureFixture
) -> None:
    """An IMU in FRD (or in deg/s) must not bend the frame: the heading blend refuses it."""
    gyro = -orbit10.gyro_rad_s if garble == "sign" else np.degrees(orbit10.gyro_rad_s)
    np.testing.assert_array_equal(
        process_log(_with(orbit10, gyro_rad_s=gyro), TamConfig()).trajectory.T,
        process_log(orbit10, GYRO_OFF).trajectory.T,
    )
    assert "the gyro's turn disagrees with RO's" in caplog.text
