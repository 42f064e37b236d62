"""Robust Gauss-Newton estimation of a sweep's correction ξ (thesis §8-3) with an RO prior and
degeneracy handling.

Residuals are point-to-line distances (corners) and point-to-plane distances (surfaces), every
point moved by its own time fraction ``s`` (deskew). A Gaussian prior pulls ξ toward 0 (= trust
RO's motion over the sweep). Directions the scene does not constrain are found from the
eigenvalues of the data's normal equations; there the data's steps leave ξ at RO (its component
set to 0) instead of drifting. The solution is then fused with the rate prior
(agent/odometry/rate_prior.py), if given and not gated out: in those directions it carries the
previous sweep's rate on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agent.odometry.config import MatchingConfig
from agent.odometry.correspondences import Geometry, PlaneTarget, TargetCloud
from agent.odometry.rate_prior import RatePrior

FloatArray = npt.NDArray[np.float64]
logger = logging.getLogger(__name__)

LEVER_M = 1.0
"""Lever arm at which a rotation is compared with a translation in the degeneracy test."""
SCALE = np.diag([1.0 / LEVER_M] * 3 + [1.0] * 3)
"""ξ = SCALE·y: the degeneracy test's space, rotations at :data:`LEVER_M`."""
INV_SCALE = np.linalg.inv(SCALE)


@dataclass(frozen=True, slots=True)
class SourcePoints:
    """Feature points of the sweep being registered, relative to the pivot: ``q = P(t)·p − c0``."""

    q: FloatArray  # (M, 3) predicted odom position − pivot
    s: FloatArray  # (M,) time fraction in the sweep


@dataclass(frozen=True, slots=True)
class TargetFactor:
    """What one target cloud's correspondences say at the solution, for the pose graph:
    ``½·zᵀHz + gᵀz`` (12-dim) for ``z = (u, w)``, where a feature point at time fraction ``s``
    moves by ``w + s·u``: ``u`` the change of ξ (the motion from the previous knot), ``w`` a move
    of the previous knot relative to the target, both rigid moves ``(ω, v)`` about the pivot.
    Cauchy weights are frozen; directions the solve held at RO are left out."""

    source: int
    H: FloatArray
    g: FloatArray


@dataclass(frozen=True, slots=True)
class SolveResult:
    xi: FloatArray
    degenerate_directions: int
    correspondences: int
    residual_rms_m: float
    min_eigenvalue: float
    factors: tuple[TargetFactor, ...] = ()


def _moved(src: SourcePoints, xi: FloatArray, pivot: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Corrected odom positions and the rotated lever ``a = R(sω)q``."""
    a = Rotation.from_rotvec(src.s[:, None] * xi[None, :3]).apply(src.q)
    return pivot + a + src.s[:, None] * xi[None, 3:], a


def _rows(
    geom: Geometry, p: FloatArray, a: FloatArray, s: FloatArray, line: bool
) -> tuple[FloatArray, FloatArray]:
    """Residuals ``(K,)`` and Jacobian rows ``(K, 6)`` (for ξ: each point's rigid-move row times
    its time fraction ``s``) for one kind of correspondence."""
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


@dataclass(frozen=True, slots=True)
class _LastRows:
    """The last Gauss-Newton iteration's rows (lines first, then planes; ``keep`` of all)."""

    r: FloatArray
    J: FloatArray
    keep: npt.NDArray[np.bool_]


def _sources(lines: Geometry, planes: Geometry) -> npt.NDArray[np.int64]:
    """Target label of every row, lines first (0 where a target is a single cloud)."""
    return np.concatenate(
        [
            g.source if g.source is not None else np.zeros(g.index.size, np.int64)
            for g in (lines, planes)
        ]
    )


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
    with_factors: bool = False,
    rate_prior: RatePrior | None = None,
) -> SolveResult:
    """Estimate ξ by iterating correspondence search and robust Gauss-Newton steps, then fuse
    it with ``rate_prior`` (the factors are carried to the fused ξ)."""
    xi = np.zeros(6) if xi_init is None else xi_init.astype(np.float64).copy()
    prior = np.diag([1.0 / config.prior_sigma_rad**2] * 3 + [1.0 / config.prior_sigma_m**2] * 3)
    degenerate = 0
    count = 0
    rms = float("nan")
    min_eig = float("nan")
    xi_searched: FloatArray | None = None
    last: tuple[_LastRows, FloatArray, FloatArray | None, FloatArray] | None = None
    information = prior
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
                last = None
                break
            w = 1.0 / (1.0 + (r / config.robust_scale_m) ** 2)  # Cauchy: outliers fade out
            info = w / config.point_sigma_m**2
            H_data = (J * info[:, None]).T @ J
            g = (J * info[:, None]).T @ r + prior @ xi
            rms = float(np.sqrt(np.mean(r**2)))
            H_scaled = SCALE @ H_data @ SCALE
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
                step_s = INV_SCALE @ step
                xi_s = INV_SCALE @ xi
                step_s -= V_weak @ (V_weak.T @ (step_s + xi_s))
                step = SCALE @ step_s
            weak_basis: FloatArray | None = eigvec[:, weak] if degenerate else None
            last = (_LastRows(r, J, keep), info, weak_basis, np.asarray(step, dtype=np.float64))
            xi = xi + step
            information = H_data + prior
            if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-5:
                break
    if rate_prior is not None and last is not None:
        fused = rate_prior.fusion_step(xi, information)
        if fused is not None:
            xi = xi + fused
            last = (*last[:3], last[3] + fused)
    factors: tuple[TargetFactor, ...] = ()
    if with_factors and last is not None:  # the last iteration's rows are the last search's
        s_all = np.concatenate([corners.s[lines.index], surfaces.s[planes.index]])
        factors = _target_factors(*last, s_all, _sources(lines, planes))
    return SolveResult(xi, degenerate, count, rms, min_eig, factors)


def _target_factors(
    rows: _LastRows,
    info: FloatArray,
    weak_basis_scaled: FloatArray | None,
    step: FloatArray,
    s_all: FloatArray,
    sources_all: npt.NDArray[np.int64],
) -> tuple[TargetFactor, ...]:
    """Per target cloud: the data's normal equations (see :class:`TargetFactor`) from the last
    Gauss-Newton iteration's rows, the gradient carried over its ``step`` to the solution."""
    source = sources_all[rows.keep]
    order = np.argsort(source, kind="stable")  # each target's rows contiguous: no masks
    sources, starts = np.unique(source[order], return_index=True)
    J_u = rows.J[order]  # a change of ξ moves a point by s·(ω, v); a rigid move by (ω, v)
    J = J_u / np.maximum(s_all[rows.keep][order], 1e-9)[:, None]
    w = info[order, None]
    Jw, J_uw = J * w, J_u * w
    r = rows.r[order]
    Q2 = None
    if weak_basis_scaled is not None:  # held at RO there: the graph must not move them either
        # δ = SCALE·y with y in the degeneracy test's space; keep y ⊥ the weak basis
        P = np.eye(6) - weak_basis_scaled @ weak_basis_scaled.T
        Q2 = np.kron(np.eye(2), INV_SCALE @ P @ SCALE)
    out = []
    for source, a, b in zip(sources, starts, [*starts[1:], r.size], strict=True):
        H = np.empty((12, 12))
        H[:6, :6] = J_uw[a:b].T @ J_u[a:b]
        H[:6, 6:] = J_uw[a:b].T @ J[a:b]
        H[6:, :6] = H[:6, 6:].T
        H[6:, 6:] = Jw[a:b].T @ J[a:b]
        g = np.concatenate([J_uw[a:b].T @ r[a:b], Jw[a:b].T @ r[a:b]]) + H[:, :6] @ step
        if Q2 is not None:
            H, g = Q2 @ H @ Q2.T, Q2 @ g
        out.append(TargetFactor(int(source), H, g))
    return tuple(out)
