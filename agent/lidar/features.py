"""Feature selection per scan (thesis §7-2, eq. 7-1, with LOAM's rejection rules).

Every scan is split into sub-scans of consecutive beams. In each sub-scan the beams with the
largest smoothness c become *extreme corners* (a few) and *corners* (more), the smallest become
*extreme surfaces*, and every other smooth beam is a *surface*. Beams are rejected when their
window holds an invalid range, when they lie on a surface nearly parallel to the beam, or when they
sit on the far side of a depth discontinuity (possibly occluded edge). A picked feature suppresses
its neighbours. Everything is computed over the whole sweep at once: ``(scans, beams)`` arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from agent.lidar.geometry import BEAM_STEP_RAD
from agent.odometry.config import RegistrationConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class ScanFeatures:
    """Masks over ``(scans, beams)``; ``smoothness`` is c of eq. 7-1 (NaN where undefined)."""

    smoothness: FloatArray
    extreme_corner: BoolArray
    corner: BoolArray
    extreme_surface: BoolArray
    surface: BoolArray


def _window_sums(a: FloatArray, half: int) -> FloatArray:
    """Sum over beams ``i-half .. i+half`` along the last axis (0 where the window leaves the
    scan), by cumulative sums: two passes, not one per offset."""
    beams = a.shape[-1]
    width = 2 * half + 1
    cs = np.zeros((*a.shape[:-1], beams + 1))
    np.cumsum(a, axis=-1, out=cs[..., 1:])
    out = np.zeros_like(a)
    out[..., half : beams - half] = cs[..., width:] - cs[..., : beams + 1 - width]
    return out


def smoothness(x: FloatArray, y: FloatArray, valid: BoolArray, window: int) -> FloatArray:
    """Eq. 7-1 in the scan plane: c = |Σ_j (X_i − X_j)| / (|S|·|X_i|); NaN if undefined."""
    half = window // 2
    n_neighbours = 2 * half
    x0, y0 = np.where(valid, x, 0.0), np.where(valid, y, 0.0)
    dx = (n_neighbours + 1) * x0 - _window_sums(x0, half)
    dy = (n_neighbours + 1) * y0 - _window_sums(y0, half)
    window_ok = _window_sums(valid.astype(np.float64), half) > n_neighbours + 0.5
    norm = np.hypot(x0, y0)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.hypot(dx, dy) / (n_neighbours * norm)
    c[~window_ok] = np.nan
    return np.asarray(c)


def reliable_mask(ranges_m: FloatArray, valid: BoolArray, params: RegistrationConfig) -> BoolArray:
    """LOAM's rejection rules: drop grazing-incidence beams and the occluded side of depth jumps."""
    reliable = valid.copy()
    gap = np.abs(np.diff(ranges_m, axis=-1))
    gap = np.where(np.isfinite(gap), gap, np.inf)
    nominal_gap = params.grazing_gap_factor * BEAM_STEP_RAD * ranges_m
    gap_before = np.full_like(ranges_m, np.inf)
    gap_after = np.full_like(ranges_m, np.inf)
    gap_before[..., 1:] = gap
    gap_after[..., :-1] = gap
    grazing = (gap_before > nominal_gap) & (gap_after > nominal_gap)
    reliable &= ~grazing

    jump = gap > params.occlusion_jump_m
    jump &= valid[..., 1:] & valid[..., :-1]
    farther_is_next = ranges_m[..., 1:] > ranges_m[..., :-1]
    occluded = np.zeros_like(valid)
    margin = params.occlusion_margin_beams
    beams = ranges_m.shape[-1]
    for k in range(margin):  # loop over the margin width, not over beams
        # far side after the jump: beams i+1 .. i+margin
        hit_after = jump & farther_is_next
        occluded[..., 1 + k :] |= hit_after[..., : beams - 1 - k]
        # far side before the jump: beams i-margin+1 .. i
        hit_before = jump & ~farther_is_next
        occluded[..., : beams - 1 - k] |= hit_before[..., k:]
    return reliable & ~occluded


def _greedy_pick(score: FloatArray, picks: int, suppression: int) -> BoolArray:
    """Pick up to ``picks`` maxima per row of ``score`` (−inf = not a candidate), suppressing
    ``suppression`` neighbours either side of each pick. Vectorised over rows."""
    rows, cols = score.shape
    work = score.copy()
    picked = np.zeros((rows, cols), dtype=bool)
    row_index = np.arange(rows)
    window = np.arange(-suppression, suppression + 1)
    for _ in range(picks):  # loop over the pick count, not over beams
        best = np.argmax(work, axis=1)
        ok = np.isfinite(work[row_index, best])
        if not ok.any():
            break
        picked[row_index[ok], best[ok]] = True
        near = np.clip(best[ok, None] + window, 0, cols - 1)  # the pick and its neighbours
        work[row_index[ok, None], near] = -np.inf
    return picked


def select_features(
    ranges_m: FloatArray, alpha_rad: FloatArray, params: RegistrationConfig
) -> ScanFeatures:
    """Classify every beam of a ``(scans, beams)`` range array (invalid ranges are NaN/inf)."""
    valid = np.isfinite(ranges_m)
    r = np.where(valid, ranges_m, 0.0)
    x, y = r * np.cos(alpha_rad), r * np.sin(alpha_rad)
    c = smoothness(x, y, valid, params.window)
    usable = reliable_mask(np.where(valid, ranges_m, np.nan), valid, params) & np.isfinite(c)

    scans, beams = ranges_m.shape
    sub = params.sub_scans
    width = beams // sub
    used = width * sub  # trailing beams (1081 = 4·270 + 1) join no sub-scan

    def per_sub_scan(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
        return a[:, :used].reshape(scans * sub, width)

    def back(mask: BoolArray) -> BoolArray:
        full = np.zeros((scans, beams), dtype=bool)
        full[:, :used] = mask.reshape(scans, used)
        return full

    c_sub = per_sub_scan(c)
    usable_sub = per_sub_scan(usable)
    offset_sub = per_sub_scan(c * np.where(valid, ranges_m, 0.0))
    corner_ok = (c_sub > params.corner_smoothness) & (offset_sub > params.corner_noise_floor_m)
    corner_score = np.where(usable_sub & corner_ok, c_sub, -np.inf)
    corner = _greedy_pick(corner_score, params.corners, params.neighbour_suppression)
    extreme_corner = _greedy_pick(
        np.where(corner, c_sub, -np.inf), params.extreme_corners, params.neighbour_suppression
    )
    surface_ok = usable_sub & (c_sub < params.surface_smoothness)
    extreme_surface = _greedy_pick(
        np.where(surface_ok, -c_sub, -np.inf), params.extreme_surfaces, params.neighbour_suppression
    )
    surface = surface_ok & ~corner
    return ScanFeatures(
        smoothness=c,
        extreme_corner=back(extreme_corner),
        corner=back(corner),
        extreme_surface=back(extreme_surface),
        surface=back(surface),
    )
