"""Sensor clock → host clock: unwrap the UTM-30LX's 24-bit ms timestamp and track its drift.

The host receives each scan some delay after the sensor stamped it; the delay is never
negative and its minimum is the true transport latency. So the host time of a sensor stamp is
a line ``host = offset + rate · sensor`` fitted over a sliding window (least squares gives the
rate, i.e. the drift), whose offset is then lowered to the window's minimum delay.
"""

from __future__ import annotations

import logging
from collections import deque

import numpy as np

from shared.timeutil import NS_PER_S

logger = logging.getLogger(__name__)

SENSOR_WRAP_MS = 1 << 24
"""The 24-bit ms counter wraps every 16 777.216 s (≈ 4.7 h)."""
WINDOW_SAMPLES = 2400
"""Samples kept for the fit (60 s at 40 Hz)."""
MIN_FIT_SPAN_S = 5.0
"""Below this sensor-time span the rate is taken as exactly 1 (too short to see drift)."""
RESET_ERROR_S = 1.0
"""A sample further than this from the prediction means the sensor clock restarted."""
NS_PER_MS = 1_000_000


class SensorClock:
    """Maps wrapping sensor ms stamps to host epoch ns; feed it every (sensor, receive) pair."""

    def __init__(self, window: int = WINDOW_SAMPLES) -> None:
        self._window = window
        self.resets = 0
        self._clear()

    def _clear(self) -> None:
        self._last_raw_ms: int | None = None
        self._wraps = 0
        self._s0_ms = 0
        self._h0_ns = 0
        self._s: deque[float] = deque(maxlen=self._window)
        self._h: deque[float] = deque(maxlen=self._window)
        self._rate = 1.0
        self._offset_s = 0.0

    def _unwrap(self, raw_ms: int) -> int:
        if self._last_raw_ms is not None and raw_ms < self._last_raw_ms - SENSOR_WRAP_MS // 2:
            self._wraps += 1
        self._last_raw_ms = raw_ms
        return raw_ms + self._wraps * SENSOR_WRAP_MS

    def update(self, sensor_ms: int, receive_ns: int) -> int:
        """Add a sample and return the host epoch ns of ``sensor_ms``."""
        if self._last_raw_ms is None:
            self._s0_ms, self._h0_ns = sensor_ms, receive_ns
        s_ms = self._unwrap(sensor_ms)
        s = (s_ms - self._s0_ms) / 1000.0
        h = (receive_ns - self._h0_ns) / NS_PER_S
        if self._s and abs(h - (self._offset_s + self._rate * s)) > RESET_ERROR_S:
            logger.warning("sensor clock jumped (%.3f s off); restarting the estimate", h - s)
            self.resets += 1
            self._clear()
            return self.update(sensor_ms, receive_ns)
        self._s.append(s)
        self._h.append(h)
        self._fit()
        return self._to_host_ns(s)

    def _fit(self) -> None:
        s = np.fromiter(self._s, dtype=np.float64, count=len(self._s))
        h = np.fromiter(self._h, dtype=np.float64, count=len(self._h))
        span = s[-1] - s[0]
        if span >= MIN_FIT_SPAN_S:
            sc, hc = s - s.mean(), h - h.mean()
            self._rate = float(np.dot(sc, hc) / np.dot(sc, sc))
        self._offset_s = float(np.min(h - self._rate * s))

    def _to_host_ns(self, s: float) -> int:
        return self._h0_ns + round((self._offset_s + self._rate * s) * NS_PER_S)

    def to_host_ns(self, sensor_ms: int) -> int:
        """Host epoch ns of a sensor stamp near the latest one, without adding a sample."""
        raw = sensor_ms + self._wraps * SENSOR_WRAP_MS
        if self._last_raw_ms is not None and sensor_ms < self._last_raw_ms - SENSOR_WRAP_MS // 2:
            raw += SENSOR_WRAP_MS
        return self._to_host_ns((raw - self._s0_ms) / 1000.0)

    @property
    def rate(self) -> float:
        """Host seconds per sensor second (1 + drift)."""
        return self._rate

    def reset(self) -> None:
        """Forget everything (the sensor was reset or replaced)."""
        self._clear()
