"""A bounded, decimated trajectory: positions of one drone in ``odom`` (ring buffer)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.timeutil import NS_PER_S

TRAJECTORY_RATE_HZ = 10.0
"""At most this many positions per second are kept."""
TRAJECTORY_CAPACITY = 36_000
"""One hour at :data:`TRAJECTORY_RATE_HZ`; older positions are dropped."""


class Trajectory:
    """Positions (m, ``odom``) with their stamps (epoch ns), decimated and bounded."""

    def __init__(
        self, rate_hz: float = TRAJECTORY_RATE_HZ, capacity: int = TRAJECTORY_CAPACITY
    ) -> None:
        self._min_step_ns = round(NS_PER_S / rate_hz)
        self._capacity = capacity
        self._xyz = np.zeros((capacity, 3), dtype=np.float64)
        self._t_ns = np.zeros(capacity, dtype=np.int64)
        self._start = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def append(self, t_ns: int, position_xyz: npt.ArrayLike) -> bool:
        """Keep the position if it is at least one decimation step after the last; a stamp that
        goes back (agent restarted, replay) starts nothing new, it is simply appended."""
        if self._size:
            last = self._t_ns[(self._start + self._size - 1) % self._capacity]
            if 0 <= t_ns - last < self._min_step_ns:
                return False
        i = (self._start + self._size) % self._capacity
        self._xyz[i] = np.asarray(position_xyz, dtype=np.float64)
        self._t_ns[i] = t_ns
        if self._size < self._capacity:
            self._size += 1
        else:
            self._start = (self._start + 1) % self._capacity
        return True

    def _order(self) -> npt.NDArray[np.intp]:
        return (self._start + np.arange(self._size)) % self._capacity

    def positions(self) -> npt.NDArray[np.float64]:
        """(N, 3) positions, oldest first (a copy)."""
        return self._xyz[self._order()]

    def times_ns(self) -> npt.NDArray[np.int64]:
        """(N,) stamps in epoch ns, oldest first (a copy)."""
        return self._t_ns[self._order()]
