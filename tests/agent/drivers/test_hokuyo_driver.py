"""The real UTM-30LX driver against the emulator on a pty: handshake, exact scans, faults."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.drivers.hokuyo.driver import HokuyoDriver, ranges_from_values
from agent.emulators.hokuyo import DMIN_MM, HokuyoEmulator
from shared import msgs
from shared.timeutil import join_stamp_ns

LOOP_S = 2.0


def wait_until(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


class Collector:
    def __init__(self) -> None:
        self.scans: list[msgs.LaserScan] = []
        self.lock = threading.Lock()

    def __call__(self, scan: msgs.LaserScan) -> None:
        with self.lock:
            self.scans.append(scan)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[tuple[HokuyoEmulator, HokuyoDriver, Collector]]:
    link = str(tmp_path / "ttyURG")
    emulator = HokuyoEmulator(link, loop_s=LOOP_S).start()
    got = Collector()
    driver = HokuyoDriver(link, got).start()
    try:
        assert wait_until(lambda: driver.state == "streaming" and len(got.scans) > 0, 5.0)
        yield emulator, driver, got
    finally:
        driver.stop()
        emulator.stop()


def test_handshake_and_scans_decoded_exactly(
    rig: tuple[HokuyoEmulator, HokuyoDriver, Collector],
) -> None:
    emulator, driver, got = rig
    time.sleep(1.0)
    commands = list(emulator.commands)
    assert commands[:6] == [b"QT", b"SCIP2.0", b"VV", b"PP", b"II", b"MD0000108000000"]
    assert driver.info["PP"]["MODL"] == "UTM-30LX" and driver.info["PP"]["DMAX"] == "60000"
    assert 38.0 <= driver.rate_hz <= 42.0
    with got.lock:
        scans = list(got.scans)
    sent = list(emulator.sent)[: len(scans)]
    assert len(sent) >= 40
    for scan, truth in zip(scans, sent, strict=False):
        np.testing.assert_array_equal(scan.ranges, ranges_from_values(truth.values, DMIN_MM))
        sim = truth.ranges_m
        finite = np.isfinite(sim)
        np.testing.assert_array_equal(np.isfinite(scan.ranges), finite)
        assert np.all(np.abs(scan.ranges[finite] - sim[finite]) <= 0.0005 + 1e-6)
        assert scan.ranges.size == 1081 and scan.header.frame_id == "laser"
    stamp_err_ms = [
        (join_stamp_ns(s.header.stamp.sec, s.header.stamp.nanosec) - t.beam0_ns) / 1e6
        for s, t in zip(scans[-20:], sent[-20:], strict=False)
    ]
    assert max(abs(e) for e in stamp_err_ms) < 10.0
    s = driver.stats()
    assert (s.corrupt, s.dropped, s.reconnects) == (0, 0, 0)


def test_corrupt_checksums_are_counted_and_the_stream_goes_on(
    rig: tuple[HokuyoEmulator, HokuyoDriver, Collector],
) -> None:
    emulator, driver, got = rig
    n0, sent0 = len(got.scans), len(emulator.sent)
    emulator.corrupt_every(8)
    time.sleep(1.0)
    emulator.drop_bytes(n_scans=2)
    time.sleep(0.5)
    emulator.corrupt_every(0)
    time.sleep(0.2)
    sent = list(emulator.sent)[sent0:]
    bad = sum(1 for s in sent if s.corrupted)
    assert bad >= 6
    assert wait_until(lambda: driver.stats().corrupt == bad, 1.0)
    assert driver.stats().dropped == 0 and driver.state == "streaming"
    good = [s for s in sent if not s.corrupted]
    assert wait_until(lambda: len(got.scans) - n0 >= len(good), 1.0)  # no good scan lost
    assert driver.stats().reconnects == 0


def test_unplug_reconnects_with_backoff_after_replug(
    rig: tuple[HokuyoEmulator, HokuyoDriver, Collector],
) -> None:
    emulator, driver, got = rig
    emulator.unplug()
    assert wait_until(lambda: driver.state == "disconnected", 2.0)
    time.sleep(1.0)
    assert driver.state == "disconnected"
    n = len(got.scans)
    emulator.replug()
    assert wait_until(lambda: driver.state == "streaming" and len(got.scans) > n + 10, 5.0)
    assert driver.stats().reconnects >= 2  # a few failed attempts while unplugged, backing off
    assert driver.stats().reconnects <= 8


def test_stall_is_reported_within_2_s_and_recovers(
    rig: tuple[HokuyoEmulator, HokuyoDriver, Collector],
) -> None:
    emulator, driver, _ = rig
    t0 = time.monotonic()
    emulator.stall(1.2)
    assert wait_until(lambda: driver.state == "stalled", 2.0)
    assert time.monotonic() - t0 < 2.0
    assert wait_until(lambda: driver.rate_hz < 20.0, 2.0)
    assert wait_until(lambda: driver.state == "streaming" and driver.rate_hz >= 38.0, 4.0)
    assert driver.stats().dropped >= 40  # the scans measured during the stall
