"""What the status panel shows for the flight controller: its odometry and its IMU, apart.

:class:`FcMonitor` is written by the driver's thread and read by anyone through
:meth:`FcMonitor.health` (a frozen :class:`FcHealth`), under one lock.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

STALE_AFTER_S = 0.5
"""No odometry for this long is ``no_data``: 50 missed samples at 100 Hz, silence, not jitter,
and well inside the 2 s in which a stopped sensor must show."""
IMU_STALE_AFTER_S = 0.5
"""The same for the IMU stream (100 Hz asked)."""
IMU_START_GRACE_S = 2.0
"""After the first request the IMU is ``waiting`` this long before it is ``no_data``: one
request round (the re-request period), in which an FC that streams has answered and started."""
RATE_WINDOW_S = 1.0
RATE_STAMPS_KEPT = 2048
"""Arrival times kept per stream: a 1 s window at up to 2 kHz."""
NS_PER_S = 1_000_000_000

ERROR_KINDS = ("bad_data", "bad_value", "unsupported_frame", "disconnect", "send_failed")
"""``bad_data``: bytes that are not MAVLink (bad CRC, garbage); ``bad_value``: a well-formed
message with non-finite numbers; ``unsupported_frame``: ODOMETRY in frames other than
LOCAL_NED/BODY_FRD; ``disconnect``: socket errors (then reconnect with backoff);
``send_failed``: a request that could not be sent."""


@dataclass(frozen=True)
class FcHealth:
    """The flight controller's state, rates and counters at one moment."""

    state: str
    """Odometry: ok | waiting (nothing yet) | no_data (silent for 0.5 s) | stopped."""
    rate_hz: float
    """Odometry messages per second over the last second."""
    errors: dict[str, int]
    """Counters, keys :data:`ERROR_KINDS`."""
    last_message_age_s: float
    """Since the last odometry message (inf: none yet)."""
    heartbeat_age_s: float
    """Since the FC's last HEARTBEAT (inf: none yet)."""
    imu_state: str = "waiting"
    """ok | waiting (FC not heard, or asked < 2 s ago) | no_data (IMU silent) |
    unsupported (the FC refused every IMU message it was asked for) | stopped."""
    imu_rate_hz: float = 0.0
    """IMU samples published per second over the last second."""
    imu_age_s: float = float("inf")
    """Since the last IMU sample (inf: none yet)."""
    imu_source: str = ""
    """The message the last IMU sample came from: HIGHRES_IMU | SCALED_IMU ("" none yet)."""
    imu_requests: dict[str, str] = field(default_factory=dict)
    """The FC's latest answer per message asked for, e.g. ``{"HIGHRES_IMU": "accepted",
    "ATTITUDE": "accepted"}``: accepted | temporarily_rejected | denied | unsupported | failed |
    in_progress | cancelled | no_answer."""


class _Rate:
    def __init__(self) -> None:
        self._stamps: deque[int] = deque(maxlen=RATE_STAMPS_KEPT)
        self.last_ns = 0

    def add(self, now_ns: int) -> None:
        self._stamps.append(now_ns)
        self.last_ns = now_ns

    def hz(self, now_ns: int) -> float:
        window_ns = RATE_WINDOW_S * NS_PER_S
        return sum(1 for s in self._stamps if now_ns - s < window_ns) / RATE_WINDOW_S

    def age_s(self, now_ns: int) -> float:
        return (now_ns - self.last_ns) / NS_PER_S if self.last_ns else float("inf")


class FcMonitor:
    """Thread-safe state behind :class:`FcHealth`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._errors = dict.fromkeys(ERROR_KINDS, 0)
        self._odometry, self._imu = _Rate(), _Rate()
        self._heartbeat_ns = 0
        self._first_request_ns = 0
        self._imu_source = ""
        self._imu_requests: dict[str, str] = {}
        self._imu_refused = False
        self.stopped = False

    def count(self, kind: str) -> None:
        with self._lock:
            self._errors[kind] += 1

    def heartbeat(self, now_ns: int) -> None:
        with self._lock:
            self._heartbeat_ns = now_ns

    def odometry(self, now_ns: int) -> None:
        with self._lock:
            self._odometry.add(now_ns)

    def imu(self, now_ns: int, source: str) -> None:
        with self._lock:
            self._imu.add(now_ns)
            self._imu_source = source

    def requested(self, now_ns: int) -> None:
        with self._lock:
            if not self._first_request_ns:
                self._first_request_ns = now_ns

    def requests(self, answers: dict[str, str], imu_refused: bool) -> None:
        """The FC's answers so far; ``imu_refused``: it said no to every IMU message asked."""
        with self._lock:
            self._imu_requests, self._imu_refused = dict(answers), imu_refused

    def imu_flowing(self, now_ns: int) -> bool:
        with self._lock:
            return self._imu.age_s(now_ns) <= IMU_STALE_AFTER_S

    def health(self) -> FcHealth:
        now = time.time_ns()
        with self._lock:
            age = self._odometry.age_s(now)
            if self.stopped:
                state = "stopped"
            elif not self._odometry.last_ns:
                state = "waiting"
            else:
                state = "ok" if age <= STALE_AFTER_S else "no_data"
            hb_age = (now - self._heartbeat_ns) / NS_PER_S if self._heartbeat_ns else float("inf")
            return FcHealth(
                state,
                self._odometry.hz(now),
                dict(self._errors),
                age,
                hb_age,
                imu_state=self._imu_state(now),
                imu_rate_hz=self._imu.hz(now),
                imu_age_s=self._imu.age_s(now),
                imu_source=self._imu_source,
                imu_requests=dict(self._imu_requests),
            )

    def _imu_state(self, now_ns: int) -> str:
        if self.stopped:
            return "stopped"
        if self._imu.age_s(now_ns) <= IMU_STALE_AFTER_S:
            return "ok"
        if self._imu_refused:
            return "unsupported"
        if self._imu.last_ns:
            return "no_data"
        asked = self._first_request_ns
        if asked and now_ns - asked > IMU_START_GRACE_S * NS_PER_S:
            return "no_data"
        return "waiting"
