"""The live calibration's ring of raw messages keeps what an offline estimate reads, the gyro
included (the odometry it runs blends RO's heading with it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agent.calibration.buffer import RawRing
from agent.offline.log_data import load_raw_log
from agent.rawlog import RawLogReader
from agent.sim.runner import write_sim_log
from shared.topics import TOPIC_IMU


def test_the_ring_holds_what_the_log_holds(tmp_path: Path) -> None:
    path = tmp_path / "o.mcap"
    write_sim_log("orbit", 4.0, 1, path, progress=False)
    ring = RawRing()
    for topic, _, msg in RawLogReader(path).messages():
        ring.add(topic, msg)
    live = ring.data(10.0, 0.0375)
    offline = load_raw_log(path)
    assert len(live.scans) == len(offline.scans)
    np.testing.assert_array_equal(live.ro.stamps_ns, offline.ro.stamps_ns)
    assert live.imu_stamps_ns.size == offline.imu_stamps_ns.size > 300
    np.testing.assert_array_equal(live.imu_stamps_ns, offline.imu_stamps_ns)
    np.testing.assert_allclose(live.gyro_rad_s, offline.gyro_rad_s)
    assert TOPIC_IMU in RawLogReader(path).topics()
