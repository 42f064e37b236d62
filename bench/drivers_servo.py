"""Benchmark helper: the MX-28 driver's CPU at full rate against the emulator on a pty.

``measure_servo_driver_cpu(duration_s)`` runs the real driver (ROBOTIS SDK) against the
in-process emulator and reports the CPU of the driver's bus thread alone (per-thread clock, so
the emulator in the same process is not counted). ``bench/drivers.py`` calls it; run alone:
``python bench/drivers_servo.py [--seconds S] [--protocol 1|2]``.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from agent.drivers.dynamixel import DynamixelDriver
from agent.emulators.dynamixel import DynamixelEmulator
from shared import msgs

WARMUP_S = 1.0


def _thread_cpu_s(thread: threading.Thread) -> float:
    ident = thread.ident
    if ident is None:
        return 0.0
    return time.clock_gettime(time.pthread_getcpuclockid(ident))


def measure_servo_driver_cpu(duration_s: float, protocol: int = 1) -> dict[str, float]:
    """Run driver + emulator for ``duration_s`` after a warm-up; CPU % of one core and rates."""
    count = 0
    lock = threading.Lock()

    def on_state(_: msgs.JointState) -> None:
        nonlocal count
        with lock:
            count += 1

    with tempfile.TemporaryDirectory() as tmp:
        link = str(Path(tmp) / "ttyDXL")
        with DynamixelEmulator(link, protocol=protocol) as emulator:
            driver = DynamixelDriver(link, on_state, protocol=protocol).start()
            try:
                time.sleep(WARMUP_S)
                bus = driver._thread  # the single bus thread the SDK runs on
                cpu0, emu0, n0, t0 = (
                    _thread_cpu_s(bus), _thread_cpu_s(emulator._thread), count, time.monotonic()
                )  # fmt: skip
                time.sleep(duration_s)
                cpu1, emu1, n1, t1 = (
                    _thread_cpu_s(bus), _thread_cpu_s(emulator._thread), count, time.monotonic()
                )  # fmt: skip
                health = driver.health()
            finally:
                driver.close()
    wall = t1 - t0
    return {
        "protocol": float(protocol),
        "rate_hz": (n1 - n0) / wall,
        "cpu_percent": 100.0 * (cpu1 - cpu0) / wall,
        "emulator_cpu_percent": 100.0 * (emu1 - emu0) / wall,
        "speed_rad_s": health.speed_rad_s,
        "speed_error_percent": 100.0 * abs(health.speed_rad_s - np.pi) / np.pi,
        "errors": float(sum(health.errors.values())),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--protocol", type=int, choices=(1, 2), default=1)
    args = parser.parse_args()
    result = measure_servo_driver_cpu(args.seconds, args.protocol)
    for key, value in result.items():
        print(f"{key:22s} {value:10.3f}")


if __name__ == "__main__":
    main()
