"""Recent corrected poses of each drone (``odom`` → ``base_link``), for tagging live images.

Fed from the registry listener (loop thread) with every decoded ``/tam/pose``; read by the image
worker thread, which may wait until a pose newer than an exposure has arrived.
"""

from __future__ import annotations

import threading
from collections import deque

import numpy as np
import numpy.typing as npt

from shared import se3

HISTORY_POSES = 3000
"""Kept per drone: 60 s at 50 Hz."""


class PoseHistory:
    """A bounded, time-ordered pose buffer per drone (thread-safe)."""

    def __init__(self, capacity: int = HISTORY_POSES) -> None:
        self._capacity = capacity
        self._poses: dict[str, deque[tuple[int, npt.NDArray[np.float64]]]] = {}
        self._changed = threading.Condition()

    def add(self, drone_id: str, stamp_ns: int, T_odom_base: npt.NDArray[np.float64]) -> None:
        """A pose; one not newer than the last (replayed, restarted agent) restarts the buffer
        only if it goes back more than the buffer spans."""
        with self._changed:
            poses = self._poses.setdefault(drone_id, deque(maxlen=self._capacity))
            if poses and stamp_ns <= poses[-1][0]:
                if stamp_ns < poses[0][0]:
                    poses.clear()
                else:
                    return
            poses.append((int(stamp_ns), np.asarray(T_odom_base, dtype=np.float64)))
            self._changed.notify_all()

    def latest_ns(self, drone_id: str) -> int | None:
        with self._changed:
            poses = self._poses.get(drone_id)
            return poses[-1][0] if poses else None

    def wait_for(self, drone_id: str, stamp_ns: int, timeout_s: float) -> bool:
        """Wait until a pose at or after ``stamp_ns`` is in; False on timeout."""
        with self._changed:
            return self._changed.wait_for(
                lambda: (self.latest_ns(drone_id) or -1) >= stamp_ns, timeout=timeout_s
            )

    def arrays(self, drone_id: str) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """``(stamps_ns (N,), T_odom_base (N, 4, 4))``, oldest first (copies)."""
        with self._changed:
            poses = list(self._poses.get(drone_id, ()))
        if not poses:
            return np.zeros(0, dtype=np.int64), se3.identity(0)
        return (
            np.array([p[0] for p in poses], dtype=np.int64),
            np.stack([p[1] for p in poses]),
        )
