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
        source = DriverSource(
            spec.lidar_link, spec.motor_link, f"udp:127.0.0.1:{port}", zero_angle_rad=0.0375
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


def test_unplugged_laser_loses_no_recorded_data_before_or_after(tmp_path: Path) -> None:
    """A laser unplugged mid-flight: reported, reconnected, and the onboard log keeps the scans
    from before and after the gap (DESIGN §7)."""
    from agent.emulators.hokuyo import HokuyoEmulator
    from agent.live.agent import LiveAgent
    from agent.rawlog import RawLogReader

    port = _free_udp_port()
    spec = FleetSpec(
        lidar=False,
        lidar_link=str(tmp_path / "ttyURG"),
        motor_link=str(tmp_path / "ttyDXL"),
        fc_target=("127.0.0.1", port),
    )
    with running_emulators(spec), HokuyoEmulator(spec.lidar_link, loop_s=20.0) as laser:
        source = DriverSource(
            spec.lidar_link, spec.motor_link, f"udp:127.0.0.1:{port}", zero_angle_rad=0.0375
        )
        agent = LiveAgent("d9", source, ["tcp/127.0.0.1:1"], tmp_path / "rec")  # no router
        runner = threading.Thread(target=agent.run)
        runner.start()
        try:
            time.sleep(3.0)  # flying: scans recorded
            laser.unplug()
            unplugged_ns = time.time_ns()
            time.sleep(1.5)
            assert source.laser.state in ("disconnected", "connecting", "stalled")
            laser.replug()
            replugged_ns = time.time_ns()
            deadline = time.monotonic() + 10.0
            while source.laser.stats().scans < 200 and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(1.0)
        finally:
            agent.stop()
            runner.join(timeout=20)
    assert agent.recorder is not None
    stamps = np.array([t for topic, t, _ in RawLogReader(agent.recorder.path).messages(["/scan"])])
    before = stamps[stamps < unplugged_ns]
    after = stamps[stamps > replugged_ns]
    assert len(before) > 60  # ~40 Hz for the seconds before the fault
    assert len(after) > 20  # and streaming again after it
    assert np.all(np.diff(stamps) > 0)
