"""A bounded trajectory trace: positions appended as the drone moves, decimated when full."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

TRACE_MIN_STEP_M = 0.02
"""A new position is kept only once the drone has moved this far from the last kept one."""
TRACE_MAX_POINTS = 20_000
"""When the trace is full every other point is dropped (the whole flight stays visible)."""


class Trace:
    """Positions in ``odom`` (m), oldest first."""

    def __init__(
        self, min_step_m: float = TRACE_MIN_STEP_M, max_points: int = TRACE_MAX_POINTS
    ) -> None:
        self.min_step_m = min_step_m
        self.max_points = max_points
        self._xyz = np.zeros((max_points, 3), np.float32)
        self._n = 0
        self.version = 0
        """Bumped on every change, so a view can tell whether to redraw."""

    def __len__(self) -> int:
        return self._n

    @property
    def points_odom(self) -> npt.NDArray[np.float32]:
        return self._xyz[: self._n]

    def append(self, position_odom: npt.ArrayLike) -> bool:
        """Add a position; returns whether it was kept."""
        p = np.asarray(position_odom, np.float32)
        if not np.isfinite(p).all():
            return False
        if self._n and np.linalg.norm(p - self._xyz[self._n - 1]) < self.min_step_m:
            return False
        if self._n == self.max_points:
            kept = self._xyz[: self._n : 2].copy()
            self._n = len(kept)
            self._xyz[: self._n] = kept
        self._xyz[self._n] = p
        self._n += 1
        self.version += 1
        return True

    def segments(self) -> npt.NDArray[np.float32]:
        """``(N-1, 2, 3)`` line segments joining consecutive positions."""
        pts = self.points_odom
        return np.stack([pts[:-1], pts[1:]], axis=1)
