"""Pose tags of inspection images: where the camera was at exposure time (pure).

The camera pose is the drone's corrected pose ``T_odom_base`` interpolated in SE(3) (slerp of the
rotation, lerp of the translation) at the exposure time, times the mount ``T_base_camera``
(:mod:`shared.camera`; OpenCV optical frame). Every tag has a quality:

- ``interpolated``: the exposure lies between two poses at most :data:`MAX_INTERPOLATION_GAP_S`
  apart; ``gap_s`` is the time between those two poses;
- ``extrapolated``: no such bracket, but a pose within :data:`MAX_POSE_DISTANCE_S`; the pose is
  carried on at the velocity of the last two poses on that side; ``extrapolated_s`` says how far;
- ``untagged``: no pose; ``reason`` says why (:data:`REASON_NO_POSE`, :data:`REASON_OFFLINE`,
  :data:`REASON_CLOCK_UNKNOWN`, :data:`REASON_NO_EXPOSURE`).

:func:`retag` recomputes a tag against a better trajectory and returns the change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from shared import se3
from shared.errors import TamError
from shared.timeutil import NS_PER_S

FloatArray = npt.NDArray[np.float64]
Quality = Literal["interpolated", "extrapolated", "untagged"]

INTERPOLATED: Quality = "interpolated"
EXTRAPOLATED: Quality = "extrapolated"
UNTAGGED: Quality = "untagged"
MAX_POSE_DISTANCE_S = 0.5
"""An exposure farther than this from every pose is untagged."""
MAX_INTERPOLATION_GAP_S = 2 * MAX_POSE_DISTANCE_S
"""Two poses farther apart than this are not interpolated between."""
REASON_NO_POSE = "no pose within 0.5 s"
REASON_OFFLINE = "drone offline"
REASON_CLOCK_UNKNOWN = "clock offset unknown"
REASON_NO_EXPOSURE = "no exposure time"
FRAME = "odom"
UNCHANGED_M = 1e-6
"""A retagged camera that moved less than this (m) and turned less than UNCHANGED_DEG is
unchanged (floating-point noise of recomputing the same pose)."""
UNCHANGED_DEG = 1e-6


class TaggingError(TamError, ValueError):
    """A malformed trajectory or tag record."""


@dataclass(frozen=True, slots=True)
class ImageTag:
    """The pose tag of one image. ``T_odom_camera`` is None exactly when untagged."""

    stamp_ns: int | None
    quality: Quality
    T_odom_camera: FloatArray | None = None
    gap_s: float | None = None
    extrapolated_s: float | None = None
    reason: str | None = None

    @property
    def tagged(self) -> bool:
        return self.T_odom_camera is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``position`` [x, y, z] m and ``orientation_wxyz`` in ``odom`` (as the HTTP
        API's poses), or nulls when untagged."""
        position: list[float] | None = None
        wxyz: list[float] | None = None
        if self.T_odom_camera is not None:
            t, q_xyzw = se3.to_translation_quaternion(self.T_odom_camera)
            position = [float(v) for v in t]
            wxyz = [float(v) for v in se3.quat_xyzw_to_wxyz(q_xyzw)]
        return {
            "t": None if self.stamp_ns is None else self.stamp_ns / NS_PER_S,
            "stamp_ns": self.stamp_ns,
            "quality": self.quality,
            "frame": FRAME,
            "position": position,
            "orientation_wxyz": wxyz,
            "gap_s": self.gap_s,
            "extrapolated_s": self.extrapolated_s,
            "reason": self.reason,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ImageTag:
        """Inverse of :meth:`to_dict`; raises :class:`TaggingError` on a malformed record."""
        try:
            quality = data["quality"]
            if quality not in (INTERPOLATED, EXTRAPOLATED, UNTAGGED):
                raise TaggingError(f"unknown tag quality {quality!r}")
            T = None
            if data.get("position") is not None:
                wxyz = np.asarray(data["orientation_wxyz"], dtype=np.float64)
                T = se3.from_translation_quaternion(data["position"], se3.quat_wxyz_to_xyzw(wxyz))
            if (T is None) != (quality == UNTAGGED):
                raise TaggingError("a tag has a pose exactly when it is not untagged")
            stamp = data.get("stamp_ns")
            return cls(
                None if stamp is None else int(stamp),
                quality,
                T,
                _opt_float(data.get("gap_s")),
                _opt_float(data.get("extrapolated_s")),
                data.get("reason"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, TaggingError):
                raise
            raise TaggingError(f"malformed tag: {exc}") from None


def _opt_float(value: Any) -> float | None:
    return None if value is None else float(value)


def untagged(stamp_ns: int | None, reason: str) -> ImageTag:
    return ImageTag(stamp_ns, UNTAGGED, reason=reason)


def tag_image(
    stamps_ns: npt.ArrayLike,
    T_odom_base: npt.ArrayLike,
    exposure_ns: int | None,
    T_base_camera: npt.ArrayLike,
    *,
    drone_offline: bool = False,
    clock_known: bool = True,
) -> ImageTag:
    """Tag an exposure against a trajectory (stamps (N,) strictly increasing int ns, poses
    (N, 4, 4)). ``drone_offline`` only changes the reason of an untagged result."""
    if exposure_ns is None:
        return untagged(None, REASON_NO_EXPOSURE)
    if not clock_known:
        return untagged(exposure_ns, REASON_CLOCK_UNKNOWN)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    T_arr = np.asarray(T_odom_base, dtype=np.float64)
    if stamps.ndim != 1 or T_arr.shape != (stamps.size, 4, 4):
        raise TaggingError("need stamps (N,) and poses (N, 4, 4)")
    if stamps.size == 0:
        return untagged(exposure_ns, REASON_OFFLINE if drone_offline else REASON_NO_POSE)
    t = int(exposure_ns)
    hi = int(np.searchsorted(stamps, t, side="left"))  # first stamp >= t
    if hi < stamps.size and stamps[hi] == t:
        return ImageTag(t, INTERPOLATED, se3.compose(T_arr[hi], T_base_camera), gap_s=0.0)
    lo = hi - 1
    if lo >= 0 and hi < stamps.size:
        gap_ns = int(stamps[hi] - stamps[lo])
        if gap_ns <= MAX_INTERPOLATION_GAP_S * NS_PER_S:
            alpha = (t - int(stamps[lo])) / gap_ns
            T = se3.interpolate(T_arr[lo], T_arr[hi], alpha)
            return ImageTag(t, INTERPOLATED, se3.compose(T, T_base_camera), gap_s=gap_ns / NS_PER_S)
    return _extrapolate(stamps, T_arr, t, lo, hi, T_base_camera, drone_offline)


def _extrapolate(
    stamps: npt.NDArray[np.int64],
    T_arr: FloatArray,
    t: int,
    lo: int,
    hi: int,
    T_base_camera: npt.ArrayLike,
    drone_offline: bool,
) -> ImageTag:
    d_lo = t - int(stamps[lo]) if lo >= 0 else None
    d_hi = int(stamps[hi]) - t if hi < stamps.size else None
    use_lo = d_hi is None or (d_lo is not None and d_lo <= d_hi)
    nearest_ns = d_lo if use_lo else d_hi
    assert nearest_ns is not None
    if nearest_ns > MAX_POSE_DISTANCE_S * NS_PER_S:
        return untagged(t, REASON_OFFLINE if drone_offline else REASON_NO_POSE)
    # The two poses on the near side, carried on at their velocity (one pose: held).
    i, j = (lo - 1, lo) if use_lo else (hi + 1, hi)
    if (
        0 <= i < stamps.size
        and abs(int(stamps[j] - stamps[i])) <= MAX_INTERPOLATION_GAP_S * NS_PER_S
    ):
        alpha = (t - int(stamps[i])) / int(stamps[j] - stamps[i])
        T = se3.interpolate(T_arr[i], T_arr[j], alpha)
    else:
        T = T_arr[j]
    return ImageTag(
        t, EXTRAPOLATED, se3.compose(T, T_base_camera), extrapolated_s=nearest_ns / NS_PER_S
    )


@dataclass(frozen=True, slots=True)
class TagChange:
    """What retagging changed: the new tag, the quality before, and how far the camera moved
    (m) and turned (deg) — None unless both tags have a pose."""

    tag: ImageTag
    previous_quality: Quality
    moved_m: float | None
    turned_deg: float | None

    @property
    def changed(self) -> bool:
        if self.tag.quality != self.previous_quality:
            return True
        moved = (self.moved_m or 0.0) > UNCHANGED_M
        return bool(moved or (self.turned_deg or 0.0) > UNCHANGED_DEG)

    def to_dict(self) -> dict[str, Any]:
        return {
            "previous_quality": self.previous_quality,
            "quality": self.tag.quality,
            "moved_m": self.moved_m,
            "turned_deg": self.turned_deg,
        }


def retag(
    previous: ImageTag,
    stamps_ns: npt.ArrayLike,
    T_odom_base: npt.ArrayLike,
    T_base_camera: npt.ArrayLike,
) -> TagChange:
    """Recompute ``previous`` against a better trajectory (same exposure time) and report the
    change. An image untagged for want of a clock or an exposure time stays untagged."""
    clock_known = previous.reason not in (REASON_CLOCK_UNKNOWN,)
    tag = tag_image(
        stamps_ns, T_odom_base, previous.stamp_ns, T_base_camera, clock_known=clock_known
    )
    moved = turned = None
    if previous.T_odom_camera is not None and tag.T_odom_camera is not None:
        delta = se3.relative(previous.T_odom_camera, tag.T_odom_camera)
        moved = float(np.linalg.norm(delta[:3, 3]))
        turned = float(np.degrees(se3.rotation_angle_rad(delta)))
    return TagChange(tag, previous.quality, moved, turned)
