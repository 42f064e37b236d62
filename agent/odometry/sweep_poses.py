"""Per-beam poses of a sweep, cheaply: exact at each scan's first and last beam, linear between.

Within one 25 ms scan the drone turns at most a degree or two, so interpolating the rotation
matrix elementwise between the scan's end poses is accurate to ~1e-5 rad, and it avoids a slerp
per beam (40 000 per sweep).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from agent.lidar.sweeps import Sweep

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class SweepPoses:
    """``T_odom_base`` at every beam of ``sweep`` from ``pose_at(times_ns) -> (M, 4, 4)``."""

    def __init__(self, sweep: Sweep, pose_at: Callable[[FloatArray], FloatArray]) -> None:
        scans, beams = sweep.ranges_m.shape
        self.beams = beams
        times = sweep.beam_dt_ns + sweep.t0_ns
        self.t_first = times[:, 0]
        self.t_last = times[:, -1]
        T = pose_at(np.concatenate([self.t_first, self.t_last]))
        self.T_first, self.T_last = T[:scans], T[scans:]
        self._u = (times - self.t_first[:, None]) / np.maximum(self.t_last - self.t_first, 1.0)[
            :, None
        ]

    def transform(self, flat_index: IntArray, p_base: FloatArray) -> FloatArray:
        """Points of grid cells ``flat_index`` (into ``(scans, beams)``) from base_link to odom."""
        s = flat_index // self.beams
        u = self._u.reshape(-1)[flat_index][:, None]
        Ta, Tb = self.T_first[s], self.T_last[s]
        pa = np.einsum("mij,mj->mi", Ta[:, :3, :3], p_base) + Ta[:, :3, 3]
        pb = np.einsum("mij,mj->mi", Tb[:, :3, :3], p_base) + Tb[:, :3, 3]
        return np.asarray(pa + u * (pb - pa))

    def transform_grid(
        self, points_base: FloatArray, valid: npt.NDArray[np.bool_], beam_stride: int = 1
    ) -> FloatArray:
        """The ``(scans, beams, 3)`` grid (every ``beam_stride``-th beam) to odom; NaN where not
        ``valid``. One batched matrix product per scan instead of a matrix per point."""
        p = points_base[:, ::beam_stride]
        u = self._u[:, ::beam_stride, None]
        Ra, Rb = self.T_first[:, :3, :3], self.T_last[:, :3, :3]
        pa = p @ Ra.transpose(0, 2, 1) + self.T_first[:, None, :3, 3]
        pb = p @ Rb.transpose(0, 2, 1) + self.T_last[:, None, :3, 3]
        grid = pa + u * (pb - pa)
        grid[~valid[:, ::beam_stride]] = np.nan
        return np.asarray(grid)
