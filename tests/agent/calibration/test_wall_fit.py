"""The wall RANSAC: degenerate point triples never win, every still sweep of a hover finds the
wall (a CI run once saw 1 of 2 sweeps fail, from a triple with a repeated point)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agent.calibration.sweeps import log_sweeps
from agent.calibration.wall import _plane_through, _still_sweeps, fit_wall
from agent.offline.log_data import load_raw_log
from tests.agent.calibration.conftest import RECORDED_RAD, STATIC_TRUE_RAD


def _wall_and_floor(rng: np.random.Generator, wall_yaw_rad: float) -> np.ndarray:
    """600 points on a vertical wall 4 m ahead (normal at ``wall_yaw_rad``), 400 on the floor."""
    normal = np.array([math.cos(wall_yaw_rad), math.sin(wall_yaw_rad), 0.0])
    along = np.array([-normal[1], normal[0], 0.0])
    s = rng.uniform(-2.0, 2.0, 600)
    z = rng.uniform(-1.0, 2.0, 600)
    wall = 4.0 * normal + s[:, None] * along + z[:, None] * np.array([0.0, 0.0, 1.0])
    wall += rng.normal(0.0, 0.005, wall.shape) * normal
    floor = np.column_stack([rng.uniform(1.0, 3.5, 400), rng.uniform(-2.0, 2.0, 400),
                             np.full(400, -1.5)])  # fmt: skip
    return np.vstack([wall, floor])


def test_a_triple_with_a_repeated_or_collinear_point_is_no_plane() -> None:
    p = np.array([
        [[4.0, 0.0, 0.0], [4.0, 1.0, 0.0], [4.0, 0.0, 1.0]],   # a plane: x = 4
        [[4.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 0.0, 1.0]],   # repeated point
        [[4.0, 0.0, 0.0], [4.0, 1.0, 1.0], [4.0, 2.0, 2.0]],   # collinear
    ])  # fmt: skip
    n, d, plane = _plane_through(p)
    assert plane.tolist() == [True, False, False]
    assert np.allclose(np.abs(n[0]), [1.0, 0.0, 0.0]) and abs(abs(d[0]) - 4.0) < 1e-12


@pytest.mark.parametrize("wall_yaw_deg", [0.0, 3.0, -7.0])
def test_the_wall_is_found_whatever_triples_are_drawn(wall_yaw_deg: float) -> None:
    # 1000 points, all sampled: over 256 triples a repeated point is more likely than not.
    points = _wall_and_floor(np.random.default_rng(1), math.radians(wall_yaw_deg))
    for seed in range(40):
        fit = fit_wall(points, np.random.default_rng(seed))
        assert fit is not None, f"seed {seed}"
        assert math.degrees(fit.yaw_rad) == pytest.approx(wall_yaw_deg, abs=0.1)
        assert 550 <= fit.inliers <= 600


def test_every_still_sweep_of_a_hover_shows_the_wall(square_static_log: Path) -> None:
    data = load_raw_log(square_static_log)
    still = _still_sweeps(data, log_sweeps(data, RECORDED_RAD))
    assert len(still) >= 10
    rng = np.random.default_rng(0)
    yaws_deg = []
    for sweep in still:
        fit = fit_wall(sweep.points_base[np.isfinite(sweep.ranges_m)], rng)
        assert fit is not None, f"sweep at {sweep.t0_ns} ns shows no wall"
        yaws_deg.append(math.degrees(fit.yaw_rad))
    # the recorded zero angle is short of the truth: the wall appears turned by the difference
    assert np.median(yaws_deg) == pytest.approx(math.degrees(STATIC_TRUE_RAD - RECORDED_RAD),
                                                abs=0.1)  # fmt: skip
