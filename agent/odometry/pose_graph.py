"""Pose-graph smoothing of the sweep knots (beyond the thesis, ch. 12: "loop closure").

While flying, each sweep is matched once, against the previous sweep and the nearest keyframes,
and its pose is final. A drift the map takes in where the scene is weak (a wall out of range, one
direction barely seen) stays in every keyframe placed after it, until the flight returns to where
it started and the sweeps snap back onto the first keyframes. Hindsight can do better: every match
is kept as a factor on the pair of sweep knots it relates, with the information its
correspondences carry, and all knots are re-solved at once. The snap then shows up as a
disagreement between consecutive sweeps, and least squares puts the correction where the
information is weakest: into the sweeps that let the drift in, not the ones that saw it.

Each factor is the solve's own normal equations at its solution (``½·zᵀHz + gᵀz``, see
:class:`agent.odometry.solver.TargetFactor`), with ``z`` a linear function of the knots' moves
``δ = (ω, v)`` (rad, m) about their pivots: ``z = Σ B_i·δ_{n_i}``. The factors come from converged
solves, so an unchanged graph stays where it is; one linear solve suffices for the centimetre
moves involved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.sparse import coo_matrix

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

FIXED_TARGET = -1
"""Target of a unary factor: something that does not move (the floor plane)."""
DENSE_MAX_UNKNOWNS = 1200
"""Up to this many unknowns (200 knots, a 3-minute flight) a dense solve is quicker than a sparse
one and spares importing the sparse solvers; longer flights go sparse."""
REGULARISATION = 1e-6
"""Added to the diagonal so a direction no factor constrains stays put instead of failing."""


@dataclass(frozen=True, slots=True)
class GraphFactor:
    """``½·zᵀHz + gᵀz`` with ``z = Σ_i blocks[i]·δ[nodes[i]]`` (``blocks[i]``: ``(d, 6)``; a node
    :data:`FIXED_TARGET` does not move and is left out)."""

    nodes: tuple[int, ...]
    blocks: tuple[FloatArray, ...]
    H: FloatArray
    g: FloatArray


def twist_transport(from_pivot: FloatArray, to_pivot: FloatArray) -> FloatArray:
    """6×6 ``A`` taking a small rigid move ``(ω, v)`` about ``from_pivot`` to the same move
    written about ``to_pivot``: ``v' = v + ω × (to − from)``."""
    d = to_pivot - from_pivot
    A = np.eye(6)
    A[3:, :3] = -np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    return A


@dataclass(frozen=True, slots=True)
class NormalTerms:
    """Some factors' share of the normal equations, assembled once (a live re-solve reuses
    every earlier sweep's): entries ``(rows, cols, vals)`` of the ``6N × 6N`` matrix and the
    right-hand side's ``(nodes, values (k, 6))``; ``last_node`` is the newest knot they touch."""

    rows: IntArray
    cols: IntArray
    vals: FloatArray
    rhs_nodes: IntArray
    rhs: FloatArray
    last_node: int


def assemble(factors: Sequence[GraphFactor]) -> NormalTerms:
    """The normal-equation terms of ``factors`` (a fixed target's blocks left out)."""
    groups: dict[tuple[int, int], list[GraphFactor]] = {}
    for f in factors:  # batched by shape: (nodes, dimension)
        groups.setdefault((len(f.nodes), f.H.shape[0]), []).append(f)
    r0, c0 = (a.ravel() for a in np.meshgrid(np.arange(6), np.arange(6), indexing="ij"))
    rows, cols, vals, rhs_nodes, rhs = [_NO_INT], [_NO_INT], [_NO_FLOAT], [_NO_INT], [_NO_RHS]
    for group in groups.values():
        nodes = np.array([f.nodes for f in group], dtype=np.int64)  # (F, T)
        B = np.array([f.blocks for f in group])  # (F, T, d, 6)
        B[nodes == FIXED_TARGET] = 0.0
        nodes = np.where(nodes == FIXED_TARGET, 0, nodes)  # zero blocks: no contribution
        H = np.array([f.H for f in group])
        g = np.array([f.g for f in group])
        HB = np.einsum("fde,ftej->ftdj", H, B)
        M = np.einsum("ftdi,fudj->ftuij", B, HB)  # (F, T, T, 6, 6)
        t = nodes.shape[1]
        i = np.repeat(nodes, t, axis=1).ravel()
        j = np.tile(nodes, (1, t)).ravel()
        rows.append((6 * i[:, None] + r0).ravel())
        cols.append((6 * j[:, None] + c0).ravel())
        vals.append(M.ravel())
        rhs_nodes.append(nodes.ravel())
        rhs.append(-np.einsum("ftdi,fd->fti", B, g).reshape(-1, 6))
    last = max((max(f.nodes) for f in factors), default=-1)
    return NormalTerms(
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(vals),
        np.concatenate(rhs_nodes),
        np.concatenate(rhs),
        last,
    )


_NO_INT = np.zeros(0, dtype=np.int64)
_NO_FLOAT = np.zeros(0)
_NO_RHS = np.zeros((0, 6))


def solve(
    pivots: FloatArray, factors: Sequence[GraphFactor], held: FloatArray | None = None
) -> FloatArray:
    """Moves ``(N, 6)`` of every knot about its pivot minimising the factors' sum. The first
    knot (the frame's anchor) is held still; or, with ``held`` ``(h, 6)``, the first ``h`` knots
    are held at those moves (a fixed-lag smoother's knots already settled) and only the later
    ones solved. Factors on held knots only are constants and may be left out."""
    return solve_assembled(len(pivots), [assemble(factors)], held)


def solve_assembled(
    n: int, terms: Sequence[NormalTerms], held: FloatArray | None = None
) -> FloatArray:
    """:func:`solve` from assembled terms (``n`` knots)."""
    held = np.zeros((1, 6)) if held is None else np.asarray(held, dtype=np.float64)
    h = len(held)
    diagonal = np.arange(6 * n)
    rows = np.concatenate([diagonal, *(t.rows for t in terms)])
    cols = np.concatenate([diagonal, *(t.cols for t in terms)])
    vals = np.concatenate([np.full(6 * n, REGULARISATION), *(t.vals for t in terms)])
    rhs = np.zeros((n, 6))
    for t in terms:
        np.add.at(rhs, t.rhs_nodes, t.rhs)
    H_all = coo_matrix((vals, (rows, cols)), shape=(6 * n, 6 * n)).tocsc()
    free = np.arange(6 * h, 6 * n)
    H_rows = H_all[free]
    H_free = H_rows[:, free]
    rhs_free = rhs.ravel()[free] - H_rows[:, : 6 * h] @ held.ravel()
    delta = np.zeros(6 * n)
    delta[: 6 * h] = held.ravel()
    if free.size <= DENSE_MAX_UNKNOWNS:
        delta[free] = _dense_solve(H_free.toarray(), rhs_free)
    else:
        from scipy.sparse.linalg import spsolve  # only long flights need the sparse solvers

        delta[free] = spsolve(H_free, rhs_free)
    return delta.reshape(n, 6)


def _dense_solve(H: FloatArray, b: FloatArray) -> FloatArray:
    """``H⁻¹b`` for the symmetric positive definite ``H`` (Cholesky: half LU's work), LU if
    rounding left it not quite definite."""
    try:
        factor = cho_factor(H, check_finite=False)
        return np.asarray(cho_solve(factor, b, check_finite=False), dtype=np.float64)
    except LinAlgError:
        return np.asarray(np.linalg.solve(H, b), dtype=np.float64)
