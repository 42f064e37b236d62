"""Dynamixel MX-28 spinning the laser: true continuous angle and its encoder readings.

Speed is π rad/s with a slow bounded jitter (a sum of slow sinusoids, ±0.5 % at most), so the
angle is analytic and cheap to evaluate at every beam time.
"""

from __future__ import annotations

import numpy as np

from agent.sim.primitives import FloatArray

NOMINAL_SPEED_RAD_S = np.pi
SPEED_JITTER_MAX_FRACTION = 0.005
JITTER_COMPONENTS = 3
JITTER_FREQ_RANGE_HZ = (0.02, 0.3)
ENCODER_TICKS_PER_TURN = 4096
ENCODER_TICK_RAD = 2.0 * np.pi / ENCODER_TICKS_PER_TURN
VELOCITY_UNIT_RPM = 0.114
"""MX-28 present-speed unit."""
VELOCITY_UNIT_RAD_S = VELOCITY_UNIT_RPM * 2.0 * np.pi / 60.0
ENCODER_RATE_HZ = 150.0
ENCODER_STAMP_JITTER_S = 0.4e-3
"""σ of the sampling instant about its nominal 150 Hz slot (clipped to ±3σ, keeps order)."""


class ServoModel:
    """The continuous shaft angle φ(t) (rad, t in s since start) and its quantised readings."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._amplitudes = (
            SPEED_JITTER_MAX_FRACTION / JITTER_COMPONENTS * rng.uniform(0.5, 1.0, JITTER_COMPONENTS)
        )
        self._omegas = 2.0 * np.pi * rng.uniform(*JITTER_FREQ_RANGE_HZ, JITTER_COMPONENTS)
        self._phases = rng.uniform(0.0, 2.0 * np.pi, JITTER_COMPONENTS)
        self._start_angle_rad = float(rng.uniform(0.0, 2.0 * np.pi))

    def speed(self, times_s: FloatArray) -> FloatArray:
        """True shaft speed (N,) rad/s."""
        t = np.asarray(times_s, dtype=np.float64)[..., None]
        jitter = (self._amplitudes * np.sin(self._omegas * t + self._phases)).sum(axis=-1)
        return NOMINAL_SPEED_RAD_S * (1.0 + jitter)

    def angle(self, times_s: FloatArray) -> FloatArray:
        """True continuous (unwrapped) shaft angle (N,) rad, no zero angle."""
        t = np.asarray(times_s, dtype=np.float64)[..., None]
        integral = (
            self._amplitudes
            / self._omegas
            * (np.cos(self._phases) - np.cos(self._omegas * t + self._phases))
        ).sum(axis=-1)
        return self._start_angle_rad + NOMINAL_SPEED_RAD_S * (t[..., 0] + integral)

    def readings(
        self, t0_s: float, t1_s: float, rng: np.random.Generator
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Encoder samples in slots [t0, t1): (times s, wrapped quantised angle, speed rad/s)."""
        first = int(np.ceil(t0_s * ENCODER_RATE_HZ - 1e-9))
        last = int(np.ceil(t1_s * ENCODER_RATE_HZ - 1e-9))
        nominal = np.arange(first, last) / ENCODER_RATE_HZ
        clip = 3.0 * ENCODER_STAMP_JITTER_S
        jitter = np.clip(rng.normal(0.0, ENCODER_STAMP_JITTER_S, nominal.shape), -clip, clip)
        times = np.maximum(nominal + jitter, 0.0)
        ticks = np.mod(np.round(self.angle(times) / ENCODER_TICK_RAD), ENCODER_TICKS_PER_TURN)
        speed = np.round(self.speed(times) / VELOCITY_UNIT_RAD_S) * VELOCITY_UNIT_RAD_S
        return times, ticks * ENCODER_TICK_RAD, speed
