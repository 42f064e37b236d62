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

    def load(self, kept_odom: npt.ArrayLike) -> None:
        """Replace the contents by what appending these positions one by one would leave, given
        that every one of them passes the step test (:func:`kept_indices` chose them)."""
        pts = np.asarray(kept_odom, np.float32).reshape(-1, 3)
        order = np.zeros(0, np.int64)
        taken = 0
        while taken < len(pts):
            if len(order) == self.max_points:
                order = order[::2]
            space = min(self.max_points - len(order), len(pts) - taken)
            order = np.concatenate([order, np.arange(taken, taken + space)])
            taken += space
        self._n = len(order)
        self._xyz[: self._n] = pts[order]
        self.version += 1

    def segments(self) -> npt.NDArray[np.float32]:
        """``(N-1, 2, 3)`` line segments joining consecutive positions."""
        pts = self.points_odom
        return np.stack([pts[:-1], pts[1:]], axis=1)


def kept_indices(
    positions_odom: npt.ArrayLike, min_step_m: float = TRACE_MIN_STEP_M
) -> npt.NDArray[np.int64]:
    """Indices of the positions :meth:`Trace.append` keeps (finite, far enough from the last
    kept one). Sequential by nature: run once per flight when a replay opens, not per frame."""
    pts = np.asarray(positions_odom, np.float32).reshape(-1, 3)
    finite = np.flatnonzero(np.isfinite(pts).all(axis=1))
    kept: list[int] = []
    lx = ly = lz = 0.0
    step_sq = float(np.float32(min_step_m)) ** 2
    for i, (x, y, z) in zip(finite.tolist(), pts[finite].tolist(), strict=True):
        if kept and (x - lx) ** 2 + (y - ly) ** 2 + (z - lz) ** 2 < step_sq:
            continue
        kept.append(i)
        lx, ly, lz = x, y, z
    return np.asarray(kept, np.int64)
