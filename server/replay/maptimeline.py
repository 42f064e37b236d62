"""The accumulated map as it was at any time of a flight, built once from its sweeps.

The map is the live view's :class:`server.viz.cloud.VoxelMap` fed with the same sweeps in the
same order, so it is the map the operator saw. Its points are only ever appended (each with the
log time it came in) until the map coarsens; at each coarsening the arrays of the ending epoch
are kept (a snapshot; the arrays are never modified, so keeping them costs no copy). The map at
``t`` is then the epoch that holds ``t``, points with a time ≤ ``t``: a mask, not a
re-integration — a snapshot at every sweep, at the memory cost of a few maps.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.viz.cloud import MAP_MAX_POINTS, MAP_VOXEL_M, VoxelMap


@dataclass(frozen=True, slots=True)
class _Epoch:
    end_ns: int
    """First log time (epoch ns) that no longer belongs to this epoch."""
    points_odom: npt.NDArray[np.float32]
    times_ns: npt.NDArray[np.int64]
    voxel_m: float


class MapTimeline:
    """Add sweeps in log-time order with :meth:`add`; ask :meth:`map_at` any time."""

    def __init__(self, voxel_m: float = MAP_VOXEL_M, max_points: int = MAP_MAX_POINTS) -> None:
        self._map = VoxelMap(voxel_m, max_points)
        self._epochs: list[_Epoch] = []
        self._ends: list[int] = []

    @property
    def epochs(self) -> int:
        """Coarsenings so far + 1."""
        return len(self._epochs) + 1

    @property
    def nbytes(self) -> int:
        arrays = [(e.points_odom, e.times_ns) for e in self._epochs]
        arrays.append((self._map.points_odom, self._map.times_ns))
        return sum(p.nbytes + t.nbytes for p, t in arrays)

    def add(self, points_odom: npt.NDArray[np.float32], log_time_ns: int) -> None:
        """A sweep received at ``log_time_ns`` (not earlier than the previous one)."""
        before = (self._map.points_odom, self._map.times_ns, self._map.voxel_m)
        self._map.add(points_odom, log_time_ns)
        if self._map.voxel_m != before[2]:
            self._epochs.append(_Epoch(log_time_ns, *before))
            self._ends.append(log_time_ns)

    def map_at(self, t_ns: int) -> VoxelMap:
        """A fresh :class:`VoxelMap` equal to the map once every sweep up to ``t_ns`` was in."""
        i = bisect_right(self._ends, t_ns)
        if i < len(self._epochs):
            epoch = self._epochs[i]
            points, times, voxel_m = epoch.points_odom, epoch.times_ns, epoch.voxel_m
        else:
            points, times, voxel_m = self._map.points_odom, self._map.times_ns, self._map.voxel_m
        n = int(np.searchsorted(times, t_ns, side="right"))
        return VoxelMap.restore(points[:n], times[:n], voxel_m, self._map.max_points)
