"""The real drivers read one emulated flight (``tam emulate``) as the agent's sensor source."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

from agent.emulators.fleet import FleetSpec, running_emulators
from agent.live.driver_source import DriverSource
from agent.profile import DroneProfile
from shared import msgs
from shared.topics import TOPIC_FC_ODOMETRY, TOPIC_JOINT_STATES, TOPIC_SCAN, TOPIC_TF_STATIC

READ_S = 4.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_drivers_stream_the_emulated_flight(tmp_path: Path) -> None:
    from agent.emulators.hokuyo import HokuyoEmulator

    port = _free_udp_port()
    spec = FleetSpec(
        lidar=False,  # a precomputed laser: the emulators share this process's GIL
        lidar_link=str(tmp_path / "ttyURG"),
        motor_link=str(tmp_path / "ttyDXL"),
        fc_target=("127.0.0.1", port),
    )
    with running_emulators(spec), HokuyoEmulator(spec.lidar_link, loop_s=10.0):
        profile = DroneProfile(drone_id="d1")
        source = DriverSource(
            profile, lidar=spec.lidar_link, motor=spec.motor_link, fc=f"udp:127.0.0.1:{port}"
        )
        counts: Counter[str] = Counter()
        first: dict[str, float] = {}
        scans: list[msgs.LaserScan] = []
        timer = threading.Timer(READ_S + 3.0, source.close)  # bounded even if a driver hangs
        timer.start()
        try:
            for topic, msg in source:
                counts[topic] += 1
                first.setdefault(topic, time.monotonic())
                if isinstance(msg, msgs.LaserScan):
                    scans.append(msg)
                if TOPIC_SCAN in first and time.monotonic() - first[TOPIC_SCAN] > READ_S:
                    source.close()
        finally:
            timer.cancel()
            source.close()
    assert counts[TOPIC_TF_STATIC] == 1
    assert 30 * READ_S < counts[TOPIC_SCAN] < 45 * READ_S  # 40 Hz, slack for a loaded core
    assert counts[TOPIC_JOINT_STATES] > 50 * READ_S
    assert counts[TOPIC_FC_ODOMETRY] > 50 * READ_S
    assert all(len(s.ranges) == 1081 for s in scans)
    finite = np.concatenate([s.ranges[np.isfinite(s.ranges)] for s in scans])
    assert finite.size > 0.5 * 1081 * len(scans) and finite.max() <= 30.0
    assert source.error_counts()["laser_corrupt"] <= 0.05 * counts[TOPIC_SCAN]  # loaded pty
