"""Every sensor fault, driven through the real device emulators, reaches the operator's page.

One emulated drone for the module (:mod:`tests.e2e.sensor_rig`: emulators → real drivers → real
agent → Zenoh → real server → chromium); each test injects one fault, sees the light's colour and
the agent's message change within 2 s (the contract: a sensor that stops or misbehaves shows on
the status panel within 2 s) while the other sensors are not blamed, clears it and sees the
light recover.

Needs Debian's chromium at /usr/bin/chromium (``apt-get install -y chromium``; CI installs it).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from tests.e2e.sensor_rig import SensorRig, sensor_rig

__all__ = ["sensor_rig"]  # the module's fixture

SHOWN_WITHIN_S = 2.0
"""A fault on the page within 2 s of its injection (the contract)."""
START_S = 40.0
"""From the emulators' start to every light green: the drivers connect, the servo spins up,
the rate windows fill, the first sweeps pass."""
RECOVER_S = 20.0
"""From clearing a fault to green: reconnects back off up to 2 s, the rate windows refill (2 s),
a stopped servo spins up again and its speed window refills."""
OVERLOAD = 0x20
"""The MX-28's overload bit (hardware error, the same bit in protocol 1.0 and 2.0)."""


NOMINAL = {"laser": "Hz", "servo": "rad/s", "FC": "Hz", "IMU": "Hz"}
"""A green light's message: its measurement."""


def _wait_green(rig: SensorRig, labels: tuple[str, ...], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for label in labels:
        shown = rig.wait_light(label, "green", NOMINAL[label], deadline - time.monotonic())
        assert shown, f"not nominal after {timeout_s:.0f} s: {rig.shown(label)}"


def _fault(
    rig: SensorRig,
    name: str,
    inject: Callable[[], None],
    clear: Callable[[], None],
    shows: tuple[str, str, str],
    holds: tuple[str, ...],
) -> None:
    """From green, inject, see ``shows`` (row, colour, words) within 2 s while none of the
    ``holds`` rows turned red (the fault is not blamed on them; amber they may be on a machine
    too loaded for full rates), clear, see the row green again."""
    label, colour, words = shows
    _wait_green(rig, (label,), RECOVER_S if rig.started else START_S)
    rig.started = True
    injected = time.monotonic()
    inject()
    try:
        shown = rig.wait_light(label, colour, words, SHOWN_WITHIN_S)
        after_s = time.monotonic() - injected
        assert shown, f"{name}: after {after_s:.1f} s the page shows {rig.shown(label)}"
        rig.shown_after_s[name] = round(after_s, 2)
        for other in holds:
            assert rig.row(other).locator(".light-red").count() == 0, rig.shown(other)
    finally:
        clear()
    _wait_green(rig, (label,), RECOVER_S)


def test_unplugged_laser(sensor_rig: SensorRig) -> None:
    rig = sensor_rig
    _fault(
        rig, "laser unplugged", rig.laser.unplug, rig.laser.replug,
        ("laser", "red", "laser unplugged or not answering — reconnecting"), holds=("FC",),
    )  # fmt: skip


def test_servo_hardware_error(sensor_rig: SensorRig) -> None:
    rig = sensor_rig

    def inject() -> None:
        rig.servo.faults.hardware_error = OVERLOAD

    def clear() -> None:
        rig.servo.faults.hardware_error = 0

    _fault(
        rig, "servo hardware error", inject, clear,
        ("servo", "red", "servo hardware error — land"), holds=("FC",),
    )  # fmt: skip
    assert rig.row("servo").locator(".light").get_attribute("title") == "ok · driver ok"


def test_servo_overheat(sensor_rig: SensorRig) -> None:
    rig = sensor_rig

    def inject() -> None:
        rig.servo.faults.overheated = True

    def clear() -> None:
        rig.servo.faults.overheated = False

    _fault(
        rig, "servo overheat", inject, clear,
        ("servo", "red", "servo hardware error: overheating — land"), holds=("FC",),
    )  # fmt: skip


def test_laser_stall(sensor_rig: SensorRig) -> None:
    rig = sensor_rig
    _fault(
        rig, "laser stall", lambda: rig.laser.stall(2.5), lambda: None,
        ("laser", "red", "laser stalled"), holds=("FC",),
    )  # fmt: skip


def test_laser_checksum_storm(sensor_rig: SensorRig) -> None:
    laser = sensor_rig.laser
    _fault(
        sensor_rig, "checksum storm",
        lambda: laser.corrupt_every(2), lambda: laser.corrupt_every(0),
        ("laser", "red", "laser checksum errors on scans"), holds=("FC",),
    )  # fmt: skip


def test_flight_controller_silent(sensor_rig: SensorRig) -> None:
    rig = sensor_rig

    def stall(stalled: bool) -> Callable[[], None]:
        def set_stalled() -> None:
            rig.fc.stalled = stalled

        return set_stalled

    _fault(
        rig, "FC silent", stall(True), stall(False),
        ("FC", "red", "no odometry from the flight controller"), holds=("laser",),
    )  # fmt: skip


def test_imu_silent(sensor_rig: SensorRig) -> None:
    rig = sensor_rig
    blend = rig.card.locator(".heading-blend")

    def stall(stalled: bool) -> Callable[[], None]:
        def set_stalled() -> None:
            rig.fc.imu_stalled = stalled

        return set_stalled

    _wait_green(rig, ("IMU",), RECOVER_S if rig.started else START_S)
    try:
        rig.page.wait_for_function(
            "el => el.textContent === 'heading blend active'", arg=blend.element_handle(),
            timeout=RECOVER_S * 1000,
        )  # fmt: skip
    except Exception as exc:  # Playwright's TimeoutError
        raise AssertionError(f"the page shows {blend.inner_text()!r}, {rig.shown('IMU')}") from exc
    seen_off: list[str] = []

    def inject() -> None:
        stall(True)()

    def clear() -> None:
        seen_off.append(blend.inner_text())
        stall(False)()

    _fault(
        rig, "IMU silent", inject, clear,
        ("IMU", "amber", "no IMU from the FC: heading blend off"), holds=("FC", "laser"),
    )  # fmt: skip
    assert seen_off == ["heading blend off"]
    assert blend.inner_text() == "heading blend active"
