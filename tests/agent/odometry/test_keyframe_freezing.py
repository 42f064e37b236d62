"""Old keyframes are frozen (every plane fitted, grid dropped): less memory, the same answers."""

from __future__ import annotations

import numpy as np

from agent.odometry.config import MappingConfig
from agent.odometry.local_map import Keyframe, KeyframeMap
from agent.odometry.organized import OrganizedCloud

SCANS, BEAMS = 40, 540


def _grid(seed: int = 0) -> np.ndarray:
    """A sweep-like grid: scan lines over a 6 m cylinder (the fuselage) and its floor."""
    rng = np.random.default_rng(seed)
    azimuth = np.linspace(0.0, np.pi, SCANS)[:, None]
    elevation = np.linspace(-1.3, 1.3, BEAMS)[None, :]
    direction = np.stack(
        np.broadcast_arrays(
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ),
        axis=-1,
    )
    to_wall = 6.0 / np.maximum(np.hypot(direction[..., 0], direction[..., 1]), 1e-9)
    to_floor = np.where(direction[..., 2] < 0, 2.0 / np.maximum(-direction[..., 2], 1e-9), np.inf)
    r = np.minimum(to_wall, to_floor)[..., None]
    grid = direction * r + rng.normal(0.0, 0.005, (SCANS, BEAMS, 3))
    grid[rng.random((SCANS, BEAMS)) < 0.05] = np.nan  # dropouts
    return grid


def _queries(grid: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    flat = grid.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    return flat[rng.choice(len(flat), 2000, replace=False)] + rng.normal(0.0, 0.03, (2000, 3))


def test_a_frozen_cloud_answers_as_before_with_a_quarter_of_the_memory() -> None:
    grid = _grid()
    lazy, frozen = OrganizedCloud(grid), OrganizedCloud(grid.copy())
    asked_before = _queries(grid, 1)
    lazy.fit_planes(asked_before, 5, 1.0)
    frozen.fit_planes(asked_before, 5, 1.0)
    frozen.freeze()
    assert frozen.grid is None
    assert frozen.nbytes < 0.35 * lazy.nbytes
    for queries in (asked_before, _queries(grid, 2)):  # cells fitted lazily, and new ones
        a, b = lazy.fit_planes(queries, 5, 1.0), frozen.fit_planes(queries, 5, 1.0)
        assert a.index.size > 1000
        np.testing.assert_array_equal(a.index, b.index)
        np.testing.assert_array_equal(a.centre, b.centre)
        np.testing.assert_array_equal(a.direction, b.direction)


def test_the_map_freezes_all_but_its_newest_keyframes() -> None:
    keyframes = KeyframeMap(MappingConfig(unfrozen_keyframes=2))
    for i in range(5):
        T = np.eye(4)
        T[0, 3] = 10.0 * i
        keyframes.insert(Keyframe(T, np.zeros((0, 3)), OrganizedCloud(_grid(i))))
    frozen = [k.surfaces.grid is None for k in keyframes.keyframes]
    assert frozen == [True, True, True, False, False]


def test_the_previous_sweep_is_not_matched_twice_once_it_is_a_keyframe() -> None:
    """The tracker matches the previous sweep and the nearest keyframes; when the previous sweep
    has just become a keyframe, it must not also come back as one of those (double weight)."""
    keyframes = KeyframeMap(MappingConfig(match_keyframes=2))
    inserted = []
    for i in range(4):
        T = np.eye(4)
        T[0, 3] = 4.0 * i
        inserted.append(Keyframe(T, np.zeros((0, 3)), OrganizedCloud(_grid(i))))
        keyframes.insert(inserted[-1])
    previous = inserted[-1]
    near = keyframes.nearest(previous.T_odom_base[:3, 3], exclude=previous)
    assert [k is previous for k in near] == [False, False]
    assert near[0] is inserted[2] and near[1] is inserted[1]
