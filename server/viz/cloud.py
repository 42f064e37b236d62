"""Point clouds for the 3D view: height colours and a bounded voxel map."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.voxel import voxel_keys

FloatArray = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]

MAP_VOXEL_M = 0.10
"""Starting edge of the accumulated map's voxels (m); doubled whenever the map is full."""
MAP_MAX_POINTS = 300_000
"""Upper bound on map points sent to the browser (float32 → 3.6 MB)."""
HEIGHT_COLOUR_SPAN_M = 6.0
"""A height change of this much walks the whole colour ramp (hangar floor to roof)."""


def height_colours(points_odom: FloatArray) -> npt.NDArray[np.uint8]:
    """RGB per point from its height (blue low → green → red high), relative to the lowest."""
    if len(points_odom) == 0:
        return np.zeros((0, 3), np.uint8)
    z = points_odom[:, 2]
    u = np.clip((z - z.min()) / HEIGHT_COLOUR_SPAN_M, 0.0, 1.0)
    r = np.clip(2.0 * u - 0.5, 0.0, 1.0)
    g = 1.0 - np.abs(2.0 * u - 1.0)
    b = np.clip(1.0 - 2.0 * u + 0.5, 0.0, 1.0)
    return (np.stack([r, g, b], axis=1) * 255.0).astype(np.uint8)


class VoxelMap:
    """Accumulated map: one point per voxel, first come kept; coarsens to stay bounded.

    Every point carries the time it was added (:attr:`times_ns`, epoch ns; the stamp given to
    :meth:`add`), oldest first. Arrays are replaced, never changed in place, so a reference to
    :attr:`points_odom` / :attr:`times_ns` is a free snapshot (the replay's map timeline).
    """

    def __init__(self, voxel_m: float = MAP_VOXEL_M, max_points: int = MAP_MAX_POINTS) -> None:
        self.voxel_m = voxel_m
        self.max_points = max_points
        self.points_odom: FloatArray = np.zeros((0, 3), np.float32)
        self.times_ns: IntArray = np.zeros(0, np.int64)
        self._sorted_keys: IntArray = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.points_odom)

    @classmethod
    def restore(
        cls, points_odom: FloatArray, times_ns: IntArray, voxel_m: float, max_points: int
    ) -> VoxelMap:
        """A map holding exactly these points (one per voxel of ``voxel_m``), as if built."""
        vmap = cls(voxel_m, max_points)
        vmap.points_odom = points_odom
        vmap.times_ns = times_ns
        vmap._sorted_keys = np.sort(voxel_keys(points_odom, voxel_m))
        return vmap

    def add(self, points_odom: FloatArray, stamp_ns: int = 0) -> None:
        """Insert points added at ``stamp_ns``; voxels already occupied keep their point."""
        if len(points_odom) == 0:
            return
        keys, first = np.unique(voxel_keys(points_odom, self.voxel_m), return_index=True)
        where = np.searchsorted(self._sorted_keys, keys)
        taken = np.zeros(len(keys), bool)
        inside = where < len(self._sorted_keys)
        taken[inside] = self._sorted_keys[where[inside]] == keys[inside]
        fresh = ~taken
        if not fresh.any():
            return
        new_points = points_odom[np.sort(first[fresh])]
        self.points_odom = np.concatenate([self.points_odom, new_points.astype(np.float32)])
        self.times_ns = np.concatenate(
            [self.times_ns, np.full(len(new_points), stamp_ns, np.int64)]
        )
        self._sorted_keys = np.insert(self._sorted_keys, where[fresh], keys[fresh])
        while len(self.points_odom) > self.max_points:
            self._coarsen()

    def _coarsen(self) -> None:
        self.voxel_m *= 2.0
        keys, first = np.unique(voxel_keys(self.points_odom, self.voxel_m), return_index=True)
        first.sort()
        self.points_odom = self.points_odom[first]
        self.times_ns = self.times_ns[first]
        self._sorted_keys = keys
