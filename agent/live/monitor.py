"""Sensor health measured on the drone: arrival rates per topic and the servo's real speed."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass

from shared import msgs
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_JOINT_STATES

RATE_WINDOW_S = 2.0
"""Rates are message counts over the last 2 s of wall clock (a stopped sensor reads 0 by 2 s)."""
COUNT_WINDOW_S = 1.0
"""Error counters are differenced over the last second: a checksum storm shows in the next
status, and a single bad reply is one in ~40 (laser) or ~150 (servo), not a storm."""
NOMINAL_SERVO_SPEED_RAD_S = math.pi
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class ServoSpeed:
    speed_rad_s: float
    deviation_pct: float


class SensorMonitor:
    """Thread-safe: :meth:`observe` from the flight loop, reads from the status thread."""

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self._window_ns = round(window_s * NS_PER_S)
        self._lock = threading.Lock()
        self._arrivals: dict[str, deque[int]] = {}
        self._first_ns: dict[str, int] = {}
        self._encoder: deque[tuple[int, float]] = deque()  # (stamp ns, unwrapped angle rad)
        self._last_raw_rad: float | None = None
        self._unwrapped_rad = 0.0
        self._counts: dict[str, deque[tuple[int, int]]] = {}  # name → (ns, total) notes

    def observe(self, topic: str, msg: msgs.Message, now_ns: int | None = None) -> None:
        now = time.time_ns() if now_ns is None else now_ns
        with self._lock:
            arrivals = self._arrivals.setdefault(topic, deque())
            self._first_ns.setdefault(topic, now)
            arrivals.append(now)
            self._trim(arrivals, now)
            joints = msg if isinstance(msg, msgs.JointState) else None
            if topic == TOPIC_JOINT_STATES and joints is not None and joints.position.size:
                self._observe_encoder(joints.header.stamp.to_ns(), float(joints.position[0]))

    def _observe_encoder(self, stamp_ns: int, raw_rad: float) -> None:
        if self._last_raw_rad is not None:
            step = (raw_rad - self._last_raw_rad + math.pi) % TWO_PI - math.pi
            self._unwrapped_rad += step
        self._last_raw_rad = raw_rad
        self._encoder.append((stamp_ns, self._unwrapped_rad))
        while self._encoder and self._encoder[0][0] < stamp_ns - self._window_ns:
            self._encoder.popleft()

    def _trim(self, arrivals: deque[int], now_ns: int) -> None:
        while arrivals and arrivals[0] <= now_ns - self._window_ns:
            arrivals.popleft()

    def rate_hz(self, topic: str, now_ns: int | None = None) -> float:
        now = time.time_ns() if now_ns is None else now_ns
        with self._lock:
            arrivals = self._arrivals.get(topic)
            if not arrivals:
                return 0.0
            self._trim(arrivals, now)
            running_ns = now - self._first_ns[topic]
            if running_ns >= self._window_ns:
                return len(arrivals) * NS_PER_S / self._window_ns
            # Started less than a window ago: the rate over the time it has been running.
            return (len(arrivals) - 1) * NS_PER_S / running_ns if running_ns > 0 else 0.0

    def recent_rate_hz(self, topic: str, now_ns: int | None = None) -> float:
        """``topic``'s messages per second over the last :data:`COUNT_WINDOW_S` (the window
        :meth:`count_rate` differences error counters over, to set them against)."""
        now = time.time_ns() if now_ns is None else now_ns
        since_ns = now - round(COUNT_WINDOW_S * NS_PER_S)
        with self._lock:
            arrivals = self._arrivals.get(topic, ())
            recent = sum(1 for t in reversed(arrivals) if t > since_ns)
        return recent / COUNT_WINDOW_S

    def age_s(self, topic: str, now_ns: int | None = None) -> float:
        """Seconds since the last ``topic`` message arrived (inf if none ever did)."""
        now = time.time_ns() if now_ns is None else now_ns
        with self._lock:
            arrivals = self._arrivals.get(topic)
            if not arrivals:
                return float("inf")
            return (now - arrivals[-1]) / NS_PER_S

    def count_rate(self, name: str, total: int, now_ns: int | None = None) -> float:
        """Note the cumulative counter ``name`` (a driver's corrupt replies, say) at ``total``;
        returns its increase per second since the newest note at least :data:`COUNT_WINDOW_S`
        old (the oldest before there is one), 0 on the first note or when the counter went
        back, as a restarted driver's does."""
        now = time.time_ns() if now_ns is None else now_ns
        window_ns = round(COUNT_WINDOW_S * NS_PER_S)
        with self._lock:
            notes = self._counts.setdefault(name, deque())
            notes.append((now, total))
            while len(notes) > 2 and notes[1][0] <= now - window_ns:
                notes.popleft()
            t0, n0 = notes[0]
        if now <= t0 or total < n0:
            return 0.0
        return (total - n0) * NS_PER_S / (now - t0)

    def servo_speed(self) -> ServoSpeed | None:
        """Mean speed over the window from encoder positions (None before two samples)."""
        with self._lock:
            if len(self._encoder) < 2:
                return None
            (t0, a0), (t1, a1) = self._encoder[0], self._encoder[-1]
        if t1 <= t0:
            return None
        speed = abs(a1 - a0) * NS_PER_S / (t1 - t0)
        deviation = 100.0 * (speed - NOMINAL_SERVO_SPEED_RAD_S) / NOMINAL_SERVO_SPEED_RAD_S
        return ServoSpeed(speed, deviation)
