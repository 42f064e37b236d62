"""The calibration manoeuvre on the live agent: when it started, and how far it has got.

:class:`Manoeuvre` answers ``cmd/calibration/manoeuvre`` (see :mod:`agent.live.calibration`):
its start is the newest sensor stamp the ring holds when the operator asks (the wall clock
before any data arrived), so the span it reports is in the sensors' own clock, and an estimate
over the manoeuvre takes exactly the data stamped since. Its progress comes from the flight
controller's poses alone (no odometry run), kept as arrays beside the raw ring
(:class:`CalibrationRing`), so answering costs only the prediction itself: it is polled once a
second while the pilot flies.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from agent.calibration import MANOEUVRE, CalibrationError, FcBiasPrior, manoeuvre_progress
from agent.calibration.buffer import RawRing, data_from_messages
from agent.calibration.manoeuvre import LEGS_PER_DIRECTION, MAX_HISTORY_S, TARGET_SIGMA_RAD
from agent.offline.log_data import PoseSeries, RawLogData
from shared import msgs, se3
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_FC_ODOMETRY

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MAX_PENDING_POSES = 1000
"""FC poses buffered as tuples before they join the arrays (10 s at the FC's 100 Hz): bounds
the memory when nobody asks, and keeps the flight loop's share to one array copy per 10 s."""
MIN_QUATERNION_NORM = 0.5
"""An FC orientation whose quaternion is further than this from unit length is not a rotation
(a corrupt message): its pose is left out."""


class FcPoses:
    """The flight controller's poses (RO) of the last ``keep_ns``, as arrays; thread-safe."""

    def __init__(self, keep_ns: int) -> None:
        self.keep_ns = keep_ns
        self._stamps: IntArray = np.empty(0, dtype=np.int64)
        self._rows: FloatArray = np.empty((0, 7))
        """x, y, z (m), then the quaternion x, y, z, w."""
        self._pending: list[tuple[float, ...]] = []
        self._pending_stamps: list[int] = []
        self._lock = threading.Lock()
        self.rejected = 0
        """Poses left out: not finite, or no rotation."""
        self.added = 0
        """Poses kept so far (it changes whenever the poses do)."""

    def add(self, stamp_ns: int, pose: msgs.Pose) -> None:
        p, q = pose.position, pose.orientation
        row = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not (all(math.isfinite(v) for v in row) and abs(norm - 1.0) < MIN_QUATERNION_NORM):
            self.rejected += 1
            return
        with self._lock:
            self._pending.append(row)
            self._pending_stamps.append(stamp_ns)
            self.added += 1
            if len(self._pending) >= MAX_PENDING_POSES:
                self._flush()

    def _flush(self) -> None:
        """Move the pending poses into the arrays and drop those older than ``keep_ns``."""
        if self._pending:
            self._stamps = np.concatenate(
                [self._stamps, np.asarray(self._pending_stamps, dtype=np.int64)]
            )
            self._rows = np.concatenate([self._rows, np.asarray(self._pending)])
            self._pending.clear()
            self._pending_stamps.clear()
        if self._stamps.size:
            keep = self._stamps >= int(self._stamps.max()) - self.keep_ns
            if not keep.all():
                self._stamps, self._rows = self._stamps[keep], self._rows[keep]

    def since(self, start_ns: int | None) -> PoseSeries:
        """The poses stamped at or after ``start_ns`` (all without), in time order, one per
        stamp."""
        with self._lock:
            self._flush()
            stamps, rows = self._stamps, self._rows
        if start_ns is not None:
            keep = stamps >= start_ns
            stamps, rows = stamps[keep], rows[keep]
        order = np.argsort(stamps, kind="stable")
        stamps, rows = stamps[order], rows[order]
        if not stamps.size:
            return PoseSeries(np.empty(0, dtype=np.int64), np.empty((0, 4, 4)))
        unique = np.concatenate([[True], np.diff(stamps) > 0])
        stamps, rows = stamps[unique], rows[unique]
        return PoseSeries(stamps, se3.from_translation_quaternion(rows[:, :3], rows[:, 3:]))


class CalibrationRing(RawRing):
    """The raw ring the estimators read, plus the FC's poses as arrays for the manoeuvre's
    progress, and the newest stamp seen (the sensors' "now")."""

    def __init__(self, keep_s: float) -> None:
        super().__init__(keep_s)
        self.fc = FcPoses(self.keep_ns)
        self.newest_ns: int | None = None

    def add(self, topic: str, msg: msgs.Message) -> None:
        super().add(topic, msg)
        header = getattr(msg, "header", None)
        if not isinstance(header, msgs.Header):
            return
        stamp = header.stamp.to_ns()
        if topic == TOPIC_FC_ODOMETRY and isinstance(msg, msgs.Odometry):
            self.fc.add(stamp, msg.pose.pose)
        if self.newest_ns is None or stamp > self.newest_ns:
            self.newest_ns = stamp

    def data_since(self, start_ns: int, zero_angle_rad: float) -> RawLogData:
        """The raw data stamped at or after ``start_ns`` (as far back as the ring holds)."""
        if self.T_base_mount is None:
            raise CalibrationError("no /tf_static mount transform received yet")
        items = [(t, m) for t, m in self.snapshot(self.keep_ns / NS_PER_S) if t >= start_ns]
        return data_from_messages(items, zero_angle_rad, self.T_base_mount)


class Manoeuvre:
    """The manoeuvre's start and its progress over ``ring``'s FC poses, predicted with the
    profile's FC bias figures ``fc_prior`` and its laser mount ``T_base_mount`` (default: the
    mount the ring received on ``/tf_static``)."""

    def __init__(
        self,
        ring: CalibrationRing,
        fc_prior: FcBiasPrior | None = None,
        T_base_mount: FloatArray | None = None,
    ) -> None:
        self.ring = ring
        self.fc_prior = fc_prior
        self.T_base_mount = T_base_mount
        self._lock = threading.Lock()
        self._started_ns: int | None = None
        self._cached: tuple[tuple[int | None, int, int | None], dict[str, Any]] | None = None
        """The last reply and what it was computed from: several pages polling the same drone
        cost one prediction per new sensor message."""

    @property
    def started_ns(self) -> int | None:
        with self._lock:
            return self._started_ns

    def start(self) -> int:
        """Mark the start now: the newest sensor stamp, else the wall clock (no data yet)."""
        newest = self.ring.newest_ns
        with self._lock:
            self._started_ns = newest if newest is not None else time.time_ns()
            return self._started_ns

    def span_s(self) -> float:
        """Seconds from the start to the newest sensor stamp (0 when never started)."""
        started, newest = self.started_ns, self.ring.newest_ns
        if started is None or newest is None:
            return 0.0
        return max(0.0, (newest - started) / NS_PER_S)

    def progress(self) -> dict[str, Any]:
        """The progress as the command replies it (see the module docstring)."""
        started = self.started_ns
        key = (started, self.ring.fc.added, self.ring.newest_ns)
        cached = self._cached
        if cached is not None and cached[0] == key:
            return cached[1]
        fc = self.ring.fc.since(started)
        mount = self.T_base_mount if self.T_base_mount is not None else self.ring.T_base_mount
        p = manoeuvre_progress(fc, fc_prior=self.fc_prior, T_base_mount=mount)
        if started is not None:
            seconds = self.span_s()
        elif len(fc):
            seconds = min(MAX_HISTORY_S, (int(fc.stamps_ns[-1]) - int(fc.stamps_ns[0])) / NS_PER_S)
        else:
            seconds = 0.0
        sigma = p.predicted_sigma_rad
        reply = {
            "predicted_sigma_rad": sigma if math.isfinite(sigma) else None,
            "target_sigma_rad": TARGET_SIGMA_RAD,
            "along_legs": p.along_legs,
            "across_legs": p.across_legs,
            "legs_per_direction": LEGS_PER_DIRECTION,
            "fraction": p.fraction,
            "done": p.done,
            "message": p.message(),
            "started_ns": started,
            "seconds": seconds,
            "instructions": MANOEUVRE,
        }
        self._cached = (key, reply)
        return reply
