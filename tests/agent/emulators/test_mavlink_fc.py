"""The MAVLink FC emulator as a ground station sees it: a bare UDP socket on loopback that asks
for the IMU, reads the answer and the stream, and compares it with the simulator's samples."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from agent.emulators.mavlink_fc import MavlinkFcEmulator, simulator_fc_samples
from agent.sim.samples import FcSample, ImuSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator

GCS_SYSTEM, GCS_COMPONENT = 255, 190
START_NS = 200_000_000


class Station:
    """A UDP socket where the emulator sends; answers go back to where its datagrams came from."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = int(self.sock.getsockname()[1])
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.mav = mavlink.MAVLink(None, GCS_SYSTEM, GCS_COMPONENT)
        self.fc_address: Any = None

    def receive(self, kind: str, timeout_s: float = 3.0) -> Any:
        """The next message of type ``kind`` (None if none in time)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data, self.fc_address = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == kind:
                    return m
        return None

    def messages(self, n: int, timeout_s: float = 5.0) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            out.extend(self.parser.parse_buffer(data) or [])
        return out

    def ask(self, message_id: int, interval_us: float) -> None:
        packet = self.mav.command_long_encode(
            1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, message_id, interval_us, 0, 0, 0, 0, 0
        ).pack(self.mav)
        self.sock.sendto(packet, self.fc_address)


@pytest.fixture
def station() -> Iterator[Station]:
    s = Station()
    yield s
    s.sock.close()


def _emulator(station: Station, **options: bool) -> MavlinkFcEmulator:
    simulator = HangarSimulator(SCENARIOS["orbit"], seed=2, start_ns=time.time_ns() + START_NS)
    return MavlinkFcEmulator(
        simulator_fc_samples(simulator, 60.0), ("127.0.0.1", station.port), **options
    )


def test_one_simulator_run_gives_fc_and_imu_samples_together() -> None:
    simulator = HangarSimulator(SCENARIOS["orbit"], seed=2, start_ns=10**18)
    events = list(simulator_fc_samples(simulator, 1.0))
    fc = [e for e in events if isinstance(e, FcSample)]
    imu = [e for e in events if isinstance(e, ImuSample)]
    assert len(fc) == len(imu) == 100  # 100 Hz each
    for a, b in zip(fc, imu, strict=True):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.T_odom_base_ro[:3, :3], b.R_odom_base)  # the FC's attitude
    assert not any(
        isinstance(e, ImuSample) for e in simulator_fc_samples(simulator, 1.0, imu=False)
    )


def test_imu_streams_only_when_asked_at_the_interval_asked(station: Station) -> None:
    with _emulator(station) as emulator:
        assert station.receive("HEARTBEAT") is not None
        # Odometry flows, the IMU does not until asked.
        before = station.messages(60)
        assert any(m.get_type() == "ODOMETRY" for m in before)
        assert not any(m.get_type() == "HIGHRES_IMU" for m in before)
        station.ask(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 20_000)  # 50 Hz
        ack = station.receive("COMMAND_ACK")
        assert ack is not None
        assert (ack.command, ack.result) == (
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_RESULT_ACCEPTED,
        )
        assert (ack.target_system, ack.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
        imu = [m for m in station.messages(200) if m.get_type() == "HIGHRES_IMU"]
        assert len(imu) >= 20
        # 50 Hz on the FC's own clock (µs since its boot).
        assert np.diff([m.time_usec for m in imu]) == pytest.approx(20_000, abs=2)
        # Switched off again with −1.
        station.ask(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, -1)
        assert station.receive("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        after = station.messages(100)
        assert not any(m.get_type() == "HIGHRES_IMU" for m in after)
    # The samples sent are the simulator's, in FRD: gyro and specific force.
    sent = list(emulator.imu_sent)[: len(imu)]
    for sample, m in zip(sent, imu, strict=True):
        gyro = frames.frd_to_flu([m.xgyro, m.ygyro, m.zgyro])
        accel = frames.frd_to_flu([m.xacc, m.yacc, m.zacc])
        np.testing.assert_allclose(gyro, sample.angular_velocity_base, atol=1e-6)
        np.testing.assert_allclose(accel, sample.linear_acceleration_base, atol=1e-5)


def test_an_fc_without_imu_says_unsupported_and_sends_none(station: Station) -> None:
    with _emulator(station, imu_supported=False):
        assert station.receive("HEARTBEAT") is not None
        for message_id in (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_SCALED_IMU):
            station.ask(message_id, 10_000)
            ack = station.receive("COMMAND_ACK")
            assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        station.ask(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000)
        assert station.receive("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        kinds = {m.get_type() for m in station.messages(300)}
        assert {"ODOMETRY", "ATTITUDE"} <= kinds
        assert not kinds & {"HIGHRES_IMU", "SCALED_IMU"}


def test_imu_stall_stops_the_imu_only(station: Station) -> None:
    with _emulator(station) as emulator:
        assert station.receive("HEARTBEAT") is not None
        station.ask(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 10_000)
        assert station.receive("HIGHRES_IMU") is not None
        emulator.imu_stalled = True
        station.messages(20)  # what was already on its way
        kinds = [m.get_type() for m in station.messages(200)]
        assert "ODOMETRY" in kinds and "HIGHRES_IMU" not in kinds
        emulator.imu_stalled = False
        assert station.receive("HIGHRES_IMU") is not None
