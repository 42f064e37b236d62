"""The local map: keyframe sweeps, each kept organized, near the drone (beyond the thesis, ch. 12).

A corrected sweep becomes a keyframe when the drone has moved ``keyframe_spacing_m`` or turned
``keyframe_angle_deg`` from every keyframe. A new sweep is refined against the
``match_keyframes`` nearest keyframes, so when an inspection flight circles back to a place it
snaps to what it saw there before and drift stays bounded. Memory is bounded by
``max_keyframes``: the keyframe farthest from the drone is dropped first. Beyond the
``unfrozen_keyframes`` newest, a keyframe has every plane fitted once (~20 ms) and its grid
dropped: 0.7 MB instead of 3 MB, same answers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agent.odometry.config import MappingConfig
from agent.odometry.correspondences import Geometry, PlaneTarget
from agent.odometry.organized import OrganizedCloud

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Keyframe:
    T_odom_base: FloatArray
    corners: FloatArray
    surfaces: OrganizedCloud
    node: int = -1
    """The sweep's position in the odometry's corrections (its pose-graph node)."""


class MultiPlaneTarget:
    """Plane correspondences from several organized clouds at once (one row per cloud match),
    each labelled with its cloud's position in ``clouds``."""

    def __init__(self, clouds: Sequence[PlaneTarget]) -> None:
        self.clouds = clouds

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        fits = [
            c.fit_planes(query, k, max_distance_m).labelled(i) for i, c in enumerate(self.clouds)
        ]
        return Geometry(
            np.concatenate([f.index for f in fits]),
            np.concatenate([f.centre for f in fits]),
            np.concatenate([f.direction for f in fits]),
            np.concatenate([f.source for f in fits if f.source is not None]),
        )


class KeyframeMap:
    def __init__(self, config: MappingConfig) -> None:
        self.config = config
        self.keyframes: list[Keyframe] = []

    def __len__(self) -> int:
        return len(self.keyframes)

    def _distances(self, position: FloatArray) -> FloatArray:
        return np.array([np.linalg.norm(k.T_odom_base[:3, 3] - position) for k in self.keyframes])

    def needs_keyframe(self, T_odom_base: FloatArray) -> bool:
        if not self.keyframes:
            return True
        d = self._distances(T_odom_base[:3, 3])
        near = np.flatnonzero(d < self.config.keyframe_spacing_m)
        for i in near:
            R_rel = self.keyframes[i].T_odom_base[:3, :3].T @ T_odom_base[:3, :3]
            angle = np.rad2deg(np.linalg.norm(Rotation.from_matrix(R_rel).as_rotvec()))
            if angle < self.config.keyframe_angle_deg:
                return False
        return True

    def insert(self, keyframe: Keyframe) -> None:
        """Add ``keyframe`` (the sweep object itself: :meth:`nearest` leaves it out by identity
        while it is also the previous sweep)."""
        self.keyframes.append(keyframe)
        if len(self.keyframes) > self.config.unfrozen_keyframes:
            self.keyframes[-self.config.unfrozen_keyframes - 1].surfaces.freeze()
        if len(self.keyframes) > self.config.max_keyframes:
            d = self._distances(keyframe.T_odom_base[:3, 3])
            del self.keyframes[int(np.argmax(d))]

    def nearest(self, position: FloatArray, exclude: Keyframe | None = None) -> list[Keyframe]:
        """The ``match_keyframes`` keyframes nearest ``position`` (``exclude`` left out)."""
        candidates = [k for k in self.keyframes if k is not exclude]
        if not candidates:
            return []
        d = np.array([np.linalg.norm(k.T_odom_base[:3, 3] - position) for k in candidates])
        return [candidates[i] for i in np.argsort(d)[: self.config.match_keyframes]]
