"""The KD tree the correspondence searches use answers as a brute-force search does."""

from __future__ import annotations

import numpy as np
import pytest

from agent.odometry.nearest import NearestTree


def _brute(points: np.ndarray, query: np.ndarray, k: int, bound: float) -> np.ndarray:
    d = np.linalg.norm(query[:, None, :] - points[None, :, :], axis=2)
    idx = np.argsort(d, axis=1)[:, :k]
    far = np.take_along_axis(d, idx, axis=1) >= bound
    return np.where(far, len(points), idx)


@pytest.mark.parametrize("k", [1, 5])
def test_neighbours_within_the_bound_match_brute_force(k: int) -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform(0.0, 10.0, (2000, 3))
    query = rng.uniform(-1.0, 11.0, (300, 3))
    dist, idx = NearestTree(points).query(query, k, 0.6)
    expected = _brute(points, query, k, 0.6)
    assert idx.dtype == np.int64
    np.testing.assert_array_equal(idx.reshape(expected.shape), expected)
    found = idx.reshape(expected.shape) < len(points)
    assert 0 < found.mean() < 1  # the bound cuts some neighbours off
    assert np.all(np.isinf(dist.reshape(expected.shape)[~found]))


def test_an_empty_tree_finds_nothing() -> None:
    dist, idx = NearestTree(np.empty((0, 3))).query(np.zeros((4, 3)), 1, 1.0)
    assert idx.tolist() == [0, 0, 0, 0] and np.all(np.isinf(dist))
    dist, idx = NearestTree(np.empty((0, 3))).query(np.zeros((4, 3)), 3, 1.0)
    assert idx.shape == (4, 3) and np.all(np.isinf(dist))


def test_an_empty_query_answers_empty() -> None:
    dist, idx = NearestTree(np.ones((5, 3))).query(np.empty((0, 3)), 1, 1.0)
    assert dist.shape == idx.shape == (0,)
