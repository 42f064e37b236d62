"""LiDAR odometry + mapping over a stream of sweeps: the loop body shared by ``tam process`` and
the live agent (one implementation).

Per sweep (thesis ch. 8, plus mapping): predict every feature point's pose from RO and the last
correction; match extreme features against the previous corrected sweep (odometry); refine all
features against the local map (mapping); detect standing still; re-transform the sweep
(§8-3-5) and keep it as the next target and in the map.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agent.lidar.sweeps import Sweep
from agent.odometry.config import TamConfig
from agent.odometry.correspondences import TargetCloud
from agent.odometry.local_map import LocalMap
from agent.odometry.motion_model import SweepCorrection, correction_matrices, correction_matrix
from agent.odometry.organized import OrganizedCloud
from agent.odometry.pose_track import PoseTrack
from agent.odometry.solver import SolveResult, SourcePoints, solve_correction
from agent.odometry.voxel import voxel_first_indices

FloatArray = npt.NDArray[np.float64]
logger = logging.getLogger(__name__)

CLOUD_VOXEL_M = 0.1
"""Downsampling of the corrected sweep cloud kept for display and export."""
HISTORY_SWEEPS = 4
"""Ring of recent corrected sweeps kept (thesis §6-2)."""


@dataclass(frozen=True, slots=True)
class SweepHealth:
    """What the operator's odometry-health light reads."""

    correspondences: int
    residual_rms_m: float
    degenerate_directions: int
    still: bool
    processing_ms: float


@dataclass(frozen=True, slots=True)
class SweepResult:
    index: int
    correction: SweepCorrection
    T_odom_base_end: FloatArray
    cloud_odom: FloatArray  # downsampled corrected sweep
    health: SweepHealth


@dataclass(slots=True)
class _Features:
    """Feature points of a sweep: base-frame positions and beam times (epoch ns, float)."""

    corner_base: FloatArray
    corner_t: FloatArray
    extreme_corner: npt.NDArray[np.bool_]
    surface_base: FloatArray
    surface_t: FloatArray
    extreme_surface: npt.NDArray[np.bool_]
    cloud_base: FloatArray
    cloud_t: FloatArray


def _features(sweep: Sweep, config: TamConfig) -> _Features:
    f = sweep.features
    t = sweep.beam_dt_ns + sweep.t0_ns
    corner = f.corner
    surf = f.surface | f.extreme_surface
    s_pts, s_t = sweep.points_base[surf], t[surf]
    keep = voxel_first_indices(s_pts, config.mapping.source_surface_voxel_m)
    extreme_s = f.extreme_surface[surf]
    keep = np.union1d(keep, np.flatnonzero(extreme_s))
    valid = np.isfinite(sweep.ranges_m)
    c_pts, c_t = sweep.points_base[valid], t[valid]
    cloud_keep = voxel_first_indices(c_pts, CLOUD_VOXEL_M)
    return _Features(
        corner_base=sweep.points_base[corner],
        corner_t=t[corner],
        extreme_corner=f.extreme_corner[corner],
        surface_base=s_pts[keep],
        surface_t=s_t[keep],
        extreme_surface=extreme_s[keep],
        cloud_base=c_pts[cloud_keep],
        cloud_t=c_t[cloud_keep],
    )


def _transform(T: FloatArray, p: FloatArray) -> FloatArray:
    """Per-point transforms ``(M, 4, 4)`` applied to ``(M, 3)``."""
    return np.einsum("mij,mj->mi", T[:, :3, :3], p) + T[:, :3, 3]


def _xi_from_matrix(D: FloatArray, pivot: FloatArray) -> FloatArray:
    R = D[:3, :3]
    return np.concatenate([Rotation.from_matrix(R).as_rotvec(), D[:3, 3] - pivot + R @ pivot])


@dataclass(slots=True)
class LidarOdometry:
    """Consumes RO poses and sweeps; produces per-sweep corrections and corrected poses."""

    config: TamConfig
    ro: PoseTrack = field(default_factory=PoseTrack)
    corrections: deque[SweepCorrection] = field(default_factory=deque)
    keep_all_corrections: bool = True
    _previous: tuple[TargetCloud, OrganizedCloud] | None = None
    _map: LocalMap | None = None
    _recent_clouds: deque[FloatArray] = field(default_factory=lambda: deque(maxlen=HISTORY_SWEEPS))

    def __post_init__(self) -> None:
        self._map = LocalMap(self.config.mapping) if self.config.mapping.enabled else None

    @property
    def C_latest(self) -> FloatArray:
        return self.corrections[-1].C_end if self.corrections else np.eye(4)

    def ready_for(self, sweep: Sweep) -> bool:
        """RO must cover the sweep's last beam before it can be processed."""
        return len(self.ro) >= 2 and self.ro.last_ns >= sweep.t1_ns

    def process(self, sweep: Sweep) -> SweepResult:
        started = time.perf_counter()
        cfg = self.config
        feats = _features(sweep, cfg)
        C_start = self.C_latest
        t0, t1 = sweep.t0_ns, sweep.t1_ns
        span = max(t1 - t0, 1)
        T_pred_end = C_start @ self.ro.at(t1)[0]
        pivot = T_pred_end[:3, 3].copy()

        def predicted(p_base: FloatArray, t: FloatArray) -> SourcePoints:
            T = C_start @ self.ro.at(t)
            return SourcePoints(_transform(T, p_base) - pivot, np.clip((t - t0) / span, 0, 1))

        corners = predicted(feats.corner_base, feats.corner_t)
        surfaces = predicted(feats.surface_base, feats.surface_t)
        xi = np.zeros(6)
        result: SolveResult | None = None
        if self._previous is not None:
            ec, es = feats.extreme_corner, feats.extreme_surface
            if not cfg.matching.extreme_only:
                ec, es = np.ones_like(ec), np.ones_like(es)
            result = solve_correction(
                SourcePoints(corners.q[ec], corners.s[ec]),
                SourcePoints(surfaces.q[es], surfaces.s[es]),
                *self._previous,
                pivot,
                cfg.matching,
            )
            xi = result.xi
        if self._map is not None and len(self._map) > 0:
            result = solve_correction(
                corners, surfaces, *self._map.targets(), pivot, cfg.matching, xi_init=xi
            )
            xi = result.xi

        still = False
        if self.corrections:
            T_start = C_start @ self.ro.at(t0)[0]
            T_end = correction_matrix(xi, pivot) @ T_pred_end
            delta = np.linalg.inv(T_start) @ T_end
            moved_m = float(np.linalg.norm(delta[:3, 3]))
            turned = float(np.linalg.norm(Rotation.from_matrix(delta[:3, :3]).as_rotvec()))
            still = moved_m < cfg.motion.still_translation_m and (
                turned < cfg.motion.still_rotation_rad
            )
            if still:  # hold the pose: RO's drift while standing still is not motion
                xi = _xi_from_matrix(T_start @ np.linalg.inv(T_pred_end), pivot)

        correction = SweepCorrection(t0, t1, C_start, xi, pivot)
        if self.corrections and not self.keep_all_corrections:
            self.corrections.popleft()
        self.corrections.append(correction)

        def corrected(p_base: FloatArray, t: FloatArray) -> FloatArray:
            s = np.clip((t - t0) / span, 0, 1)
            T = correction_matrices(xi, pivot, s) @ C_start @ self.ro.at(t)
            return _transform(T, p_base)

        def corrected_grid(sweep: Sweep) -> FloatArray:
            valid = np.isfinite(sweep.ranges_m)
            grid = np.full(sweep.points_base.shape, np.nan)
            grid[valid] = corrected(sweep.points_base[valid], sweep.beam_dt_ns[valid] + t0)
            return grid

        corners_odom = corrected(feats.corner_base, feats.corner_t)
        surfaces_odom = corrected(feats.surface_base, feats.surface_t)
        cloud_odom = corrected(feats.cloud_base, feats.cloud_t)
        self._previous = (TargetCloud(corners_odom), OrganizedCloud(corrected_grid(sweep)))
        T_end_final = correction.C_end @ self.ro.at(t1)[0]
        if self._map is not None and not still:
            self._map.insert(corners_odom, surfaces_odom, T_end_final[:3, 3])
        self._recent_clouds.append(cloud_odom)
        elapsed_ms = (time.perf_counter() - started) * 1e3
        health = SweepHealth(
            correspondences=result.correspondences if result else 0,
            residual_rms_m=result.residual_rms_m if result else float("nan"),
            degenerate_directions=result.degenerate_directions if result else 0,
            still=still,
            processing_ms=elapsed_ms,
        )
        return SweepResult(sweep.index, correction, T_end_final, cloud_odom, health)

    def corrected_poses(self, stamps_ns: npt.ArrayLike) -> FloatArray:
        """Corrected ``T_odom_base`` at RO-covered times: within a processed sweep its own motion
        model, after it the latest correction applied to RO (poses at RO's rate)."""
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        T_ro = self.ro.at(t)
        out = T_ro.copy()
        if not self.corrections:
            return out
        starts = np.array([c.t0_ns for c in self.corrections], dtype=np.int64)
        which = np.searchsorted(starts, t, side="right") - 1
        for k in np.unique(which):  # loop over sweeps, not points
            sel = which == k
            if k < 0:
                continue
            c = self.corrections[int(k)]
            out[sel] = c.corrections_at(t[sel]) @ T_ro[sel]
        return out
