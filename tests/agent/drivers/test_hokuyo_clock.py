"""Sensor clock estimator against a simulated drifting, jittery, wrapping sensor clock."""

from __future__ import annotations

import numpy as np

from agent.drivers.hokuyo.clock import SENSOR_WRAP_MS, SensorClock

NS_PER_MS = 1_000_000


def test_tracks_drift_jitter_and_a_wrap() -> None:
    rng = np.random.default_rng(3)
    drift = 80e-6  # the sensor's crystal runs 80 ppm fast
    host0_ns = 1_767_225_600 * 10**9
    start_ms = SENSOR_WRAP_MS - 60_000  # wraps after one minute
    clock = SensorClock()
    errors_ms = []
    n = 40 * 180  # three minutes at 40 Hz
    for i in range(n):
        true_host_ns = host0_ns + i * 25 * NS_PER_MS
        sensor_ms = int(start_ms + (i * 25) * (1 + drift)) % SENSOR_WRAP_MS
        delay_ns = int((2.0 + rng.exponential(1.5)) * NS_PER_MS)  # ≥ 2 ms, jittery
        estimate = clock.update(sensor_ms, true_host_ns + delay_ns)
        errors_ms.append((estimate - true_host_ns) / NS_PER_MS)
    settled = np.abs(np.array(errors_ms[40 * 30 :]) - 2.0)  # minus the constant minimum delay
    assert clock.resets == 0
    assert settled.max() < 1.5  # ms: sensor ms quantisation + minimum-delay estimate
    assert abs(clock.rate - 1 / (1 + drift)) < 20e-6


def test_restarts_when_the_sensor_clock_jumps() -> None:
    clock = SensorClock()
    for i in range(100):
        clock.update(1000 + 25 * i, i * 25 * NS_PER_MS)
    t = clock.update(5, 100 * 25 * NS_PER_MS)  # sensor reset its timer
    assert clock.resets == 1
    assert t == 100 * 25 * NS_PER_MS
