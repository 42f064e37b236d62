"""Robust Gauss-Newton estimation of a sweep's correction ξ (thesis §8-3) with an RO prior and
degeneracy handling.

Residuals are point-to-line distances (corners) and point-to-plane distances (surfaces), every
point moved by its own time fraction ``s`` (deskew). A Gaussian prior pulls ξ toward 0 (= trust
RO's motion over the sweep). Directions the scene does not constrain are found from the
eigenvalues of the data's normal equations; there ξ keeps RO (its component is set to 0) instead
of drifting.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agent.odometry.config import MatchingConfig
from agent.odometry.correspondences import Geometry, PlaneTarget, TargetCloud

FloatArray = npt.NDArray[np.float64]
logger = logging.getLogger(__name__)

LEVER_M = 1.0
"""Lever arm at which a rotation is compared with a translation in the degeneracy test."""


@dataclass(frozen=True, slots=True)
class SourcePoints:
    """Feature points of the sweep being registered, relative to the pivot: ``q = P(t)·p − c0``."""

    q: FloatArray  # (M, 3) predicted odom position − pivot
    s: FloatArray  # (M,) time fraction in the sweep


@dataclass(frozen=True, slots=True)
class SolveResult:
    xi: FloatArray
    degenerate_directions: int
    correspondences: int
    residual_rms_m: float
    min_eigenvalue: float


def _moved(src: SourcePoints, xi: FloatArray, pivot: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Corrected odom positions and the rotated lever ``a = R(sω)q``."""
    a = Rotation.from_rotvec(src.s[:, None] * xi[None, :3]).apply(src.q)
    return pivot + a + src.s[:, None] * xi[None, 3:], a


def _rows(
    geom: Geometry, p: FloatArray, a: FloatArray, s: FloatArray, line: bool
) -> tuple[FloatArray, FloatArray]:
    """Residuals ``(K,)`` and Jacobian rows ``(K, 6)`` for one kind of correspondence."""
    i = geom.index
    diff = p[i] - geom.centre
    if line:
        perp = diff - np.sum(diff * geom.direction, axis=1, keepdims=True) * geom.direction
        r = np.linalg.norm(perp, axis=1)
        u = perp / np.maximum(r, 1e-9)[:, None]
    else:
        u = geom.direction
        r = np.sum(diff * u, axis=1)
    J = np.empty((i.size, 6))
    J[:, :3] = s[i, None] * np.cross(a[i], u)
    J[:, 3:] = s[i, None] * u
    return r, J


RESEARCH_ROTATION_RAD = 2e-4
"""Correspondences are searched again only if ξ moved more than this (≈ 4 mm at 20 m)..."""
RESEARCH_TRANSLATION_M = 4e-3
"""...or this since the last search."""


def _small(delta_xi: FloatArray) -> bool:
    return bool(
        np.linalg.norm(delta_xi[:3]) < RESEARCH_ROTATION_RAD
        and np.linalg.norm(delta_xi[3:]) < RESEARCH_TRANSLATION_M
    )


def solve_correction(
    corners: SourcePoints,
    surfaces: SourcePoints,
    target_corners: TargetCloud,
    target_surfaces: PlaneTarget,
    pivot: FloatArray,
    config: MatchingConfig,
    xi_init: FloatArray | None = None,
    rounds: int | None = None,
) -> SolveResult:
    """Estimate ξ by iterating correspondence search and robust Gauss-Newton steps."""
    xi = np.zeros(6) if xi_init is None else xi_init.astype(np.float64).copy()
    prior = np.diag([1.0 / config.prior_sigma_rad**2] * 3 + [1.0 / config.prior_sigma_m**2] * 3)
    scale = np.diag([1.0 / LEVER_M] * 3 + [1.0] * 3)
    degenerate = 0
    count = 0
    rms = float("nan")
    min_eig = float("nan")
    xi_searched: FloatArray | None = None
    for _ in range(config.correspondence_rounds if rounds is None else rounds):
        if xi_searched is not None and _small(xi - xi_searched):
            break  # the pose hardly moved: the same correspondences would be found again
        p_c, _ = _moved(corners, xi, pivot)
        p_s, _ = _moved(surfaces, xi, pivot)
        k, dmax = config.neighbours, config.max_neighbour_distance_m
        lines = target_corners.fit_lines(p_c, k, dmax)
        planes = target_surfaces.fit_planes(p_s, k, dmax)
        xi_searched = xi.copy()
        for _ in range(config.solver_iterations):
            p_c, a_c = _moved(corners, xi, pivot)
            p_s, a_s = _moved(surfaces, xi, pivot)
            r_c, J_c = _rows(lines, p_c, a_c, corners.s, line=True)
            r_s, J_s = _rows(planes, p_s, a_s, surfaces.s, line=False)
            r = np.concatenate([r_c, r_s])
            J = np.concatenate([J_c, J_s])
            keep = np.abs(r) < config.max_residual_m
            r, J = r[keep], J[keep]
            count = int(r.size)
            if count < 6:
                break
            w = 1.0 / (1.0 + (r / config.robust_scale_m) ** 2)  # Cauchy: outliers fade out
            info = w / config.point_sigma_m**2
            H_data = (J * info[:, None]).T @ J
            g = (J * info[:, None]).T @ r + prior @ xi
            rms = float(np.sqrt(np.mean(r**2)))
            H_scaled = scale @ H_data @ scale
            eigval, eigvec = np.linalg.eigh(H_scaled)
            min_eig = float(eigval[0])
            logger.debug("n=%d rms=%.4f xi=%s eig=%s", count, rms, np.round(xi, 4), eigval)
            weak = eigval < 1.0 / config.degeneracy_sigma_m**2
            degenerate = int(np.count_nonzero(weak))
            step = -np.linalg.solve(H_data + prior, g)
            if degenerate:
                # Project in the scaled space: keep only well-constrained components of the step,
                # and return the degenerate components of ξ to 0 (RO's motion).
                V_weak = eigvec[:, weak]
                inv_scale = np.linalg.inv(scale)
                step_s = inv_scale @ step
                xi_s = inv_scale @ xi
                step_s -= V_weak @ (V_weak.T @ (step_s + xi_s))
                step = scale @ step_s
            xi = xi + step
            if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-5:
                break
    return SolveResult(xi, degenerate, count, rms, min_eig)
