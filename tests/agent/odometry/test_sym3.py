"""Closed-form eigen-decomposition of symmetric 3×3 stacks agrees with LAPACK's ``eigh``."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.odometry.sym3 import eigen_smallest

NORMAL_TOLERANCE_DEG = 1e-4
EIGENVALUE_TOLERANCE = 1e-7
"""Of the largest eigenvalue (m², the scale of a plane patch's scatter)."""


def _covariances(seed: int, n: int, gap: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    largest = rng.uniform(0.1, 4.0, n)
    values = np.stack([rng.uniform(0.0, 1e-4, n), largest * (1 - gap * rng.random(n)), largest], 1)
    return np.einsum("nij,nj,nkj->nik", R, values, R)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([1e-6, 0.5, 0.999]))
def test_plane_like_scatter_matches_eigh(seed: int, gap: float) -> None:
    cov = _covariances(seed, 500, gap)
    expected_values, expected_vectors = np.linalg.eigh(cov)
    values, normal = eigen_smallest(cov)
    assert np.all(np.abs(values - expected_values) <= EIGENVALUE_TOLERANCE * values[:, 2:])
    cos = np.abs(np.sum(expected_vectors[:, :, 0] * normal, axis=1))
    assert np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))).max() < NORMAL_TOLERANCE_DEG
    assert np.allclose(np.linalg.norm(normal, axis=1), 1.0)


def test_isotropic_and_zero_matrices_give_finite_unit_vectors() -> None:
    cov = np.stack([np.eye(3) * 2.0, np.zeros((3, 3))])
    values, normal = eigen_smallest(cov)
    assert np.allclose(values, [[2, 2, 2], [0, 0, 0]])
    assert np.allclose(np.linalg.norm(normal, axis=1), 1.0)
