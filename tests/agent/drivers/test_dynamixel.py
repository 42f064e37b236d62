"""The real MX-28 driver (ROBOTIS SDK) against the emulator on a pty, protocols 1.0 and 2.0."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np
import pytest

from agent.drivers.dynamixel import DynamixelDriver, DynamixelHealth
from agent.emulators.dynamixel import DynamixelEmulator, crc16
from shared import msgs

REPORT_WITHIN_S = 2.0


class Recorder:
    """Collects the driver's JointState messages (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.messages: list[msgs.JointState] = []

    def __call__(self, msg: msgs.JointState) -> None:
        with self._lock:
            self.messages.append(msg)

    def series(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            got = list(self.messages)
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got])
        return stamps, np.array([m.position[0] for m in got])


def wait_for(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


Rig = tuple[DynamixelEmulator, DynamixelDriver, Recorder]


@pytest.fixture(params=[1, 2], ids=["protocol1", "protocol2"])
def rig(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Rig]:
    link = str(tmp_path / "ttyDXL")
    emulator = DynamixelEmulator(link, protocol=request.param, seed=3).start()
    recorder = Recorder()
    driver = DynamixelDriver(link, recorder).start()
    try:
        assert wait_for(lambda: driver.health().state == "ok", REPORT_WITHIN_S)
        yield emulator, driver, recorder
    finally:
        driver.close()
        emulator.close()


def state_becomes(driver: DynamixelDriver, state: str, timeout_s: float = REPORT_WITHIN_S) -> bool:
    return wait_for(lambda: driver.health().state == state, timeout_s)


def test_handshake_and_spin_at_pi_within_one_percent(rig: Rig) -> None:
    emulator, driver, recorder = rig
    time.sleep(2.2)
    health: DynamixelHealth = driver.health()
    assert health.model_number == (29 if emulator.protocol == 1 else 30)
    assert health.protocol == emulator.protocol
    assert health.rate_hz >= 100.0
    stamps, position = recorder.series()
    recent = stamps > stamps[-1] - 2 * 10**9
    t_s = (stamps[recent] - stamps[recent][0]) / 1e9
    speed = np.polyfit(t_s, position[recent], 1)[0]
    assert speed == pytest.approx(np.pi, rel=0.01)
    assert health.speed_rad_s == pytest.approx(np.pi, rel=0.01)
    assert health.temperature_c == 42.0 and health.voltage_v == 12.0
    # A stamped reading is the true shaft angle at its stamp: within a tick + 1 ms of turning
    # typically, 5 ms at worst on a loaded machine (scheduling delays inside a transaction).
    truth = np.array([emulator.true_angle_rad(int(s)) for s in stamps[-100:]])
    error = np.abs(np.angle(np.exp(1j * (position[-100:] - truth))))
    tick_rad = 2 * np.pi / 4096
    assert np.median(error) < tick_rad + np.pi * 0.001
    assert np.percentile(error, 95) < tick_rad + np.pi * 0.005


def test_emulator_starts_with_torque_off(tmp_path: Path) -> None:
    link = str(tmp_path / "ttyDXL")
    with DynamixelEmulator(link, protocol=1) as emulator:
        port = sdk.PortHandler(link)
        assert port.openPort()
        packet = sdk.PacketHandler(1.0)
        try:
            model, result, _ = packet.ping(port, 1)
            assert (model, result) == (29, sdk.COMM_SUCCESS)
            torque, result, _ = packet.read1ByteTxRx(port, 1, 24)
            assert (torque, result) == (0, sdk.COMM_SUCCESS)
            first, _, _ = packet.read2ByteTxRx(port, 1, 36)
            time.sleep(0.2)
            second, _, _ = packet.read2ByteTxRx(port, 1, 36)
            assert first == second
            assert emulator.requests == 5
        finally:
            port.closePort()


def test_crc_agrees_with_the_sdk() -> None:
    rng = np.random.default_rng(0)
    handler = sdk.PacketHandler(2.0)
    for size in (1, 7, 64, 200):
        data = rng.integers(0, 256, size).tolist()
        assert crc16(bytes(data)) == handler.updateCRC(0, data, size)


def test_corrupt_and_dropped_bytes_are_counted_and_survived(rig: Rig) -> None:
    emulator, driver, recorder = rig
    emulator.faults.corrupt_fraction = 0.2
    emulator.faults.drop_fraction = 0.2
    assert wait_for(lambda: driver.health().errors["corrupt"] >= 10, REPORT_WITHIN_S)
    assert driver.health().errors["timeout"] + driver.health().errors["corrupt"] >= 10
    emulator.faults.corrupt_fraction = emulator.faults.drop_fraction = 0.0
    count = len(recorder.messages)
    time.sleep(0.3)
    assert len(recorder.messages) > count + 30
    assert driver.health().state == "ok"


def test_stall_is_reported_then_recovered(rig: Rig) -> None:
    emulator, driver, _ = rig
    emulator.faults.stalled = True
    assert state_becomes(driver, "no_reply")
    assert driver.health().errors["timeout"] > 0
    emulator.faults.stalled = False
    assert state_becomes(driver, "ok", 2 * REPORT_WITHIN_S)


def test_unplug_replug_reconnects(rig: Rig) -> None:
    emulator, driver, recorder = rig
    emulator.unplug()
    assert state_becomes(driver, "unplugged")
    time.sleep(0.5)
    emulator.replug()
    assert state_becomes(driver, "ok", 2 * REPORT_WITHIN_S)
    health = driver.health()
    assert health.errors["disconnect"] >= 1 and health.errors["reconnect"] >= 1
    count = len(recorder.messages)
    assert wait_for(lambda: len(recorder.messages) > count + 50, REPORT_WITHIN_S)


def test_speed_sag_raises_deviation(rig: Rig) -> None:
    emulator, driver, _ = rig
    emulator.faults.speed_factor = 0.92
    assert state_becomes(driver, "speed_deviation")
    assert driver.health().deviation_fraction == pytest.approx(0.08, abs=0.02)


def test_overheat_reports_hardware_error(rig: Rig) -> None:
    emulator, driver, _ = rig
    emulator.faults.overheated = True
    assert state_becomes(driver, "overheat")
    health = driver.health()
    assert health.hardware_error & 0x04
    assert wait_for(lambda: driver.health().temperature_c == 85.0, REPORT_WITHIN_S)
    emulator.faults.overheated = False
    assert state_becomes(driver, "ok", 2 * REPORT_WITHIN_S + 1.0)


def test_another_hardware_error_is_not_called_an_overheat(rig: Rig) -> None:
    emulator, driver, _ = rig
    emulator.faults.hardware_error = 0x20  # overload
    assert state_becomes(driver, "hardware_error")
    assert driver.health().hardware_error == 0x20
    emulator.faults.hardware_error = 0
    assert state_becomes(driver, "ok", 2 * REPORT_WITHIN_S + 1.0)
