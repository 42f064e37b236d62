"""Live hindsight: the pose graph re-solved in flight (``LidarOdometry.smooth_recent``), a
fixed-lag smoother that holds the knots older than its window and leaves the forward pass alone."""

from __future__ import annotations

import itertools

import numpy as np

from agent.odometry.config import TamConfig
from agent.odometry.motion_model import SweepCorrection
from agent.odometry.pose_graph import solve
from agent.odometry.tracker import LidarOdometry
from shared import se3
from tests.agent.odometry.corridor import corridor_truth, fly_the_corridor
from tests.agent.odometry.test_pose_graph import loop_closure_graph

NO_RELEVELING = {"leveling": {"hindsight": False}}
"""Live smoothing does not re-level the frame (the live map would have to turn with it)."""


def test_knots_held_at_the_full_solution_leave_the_rest_of_it() -> None:
    pivots, factors = loop_closure_graph()
    full = solve(pivots, factors)
    assert np.abs(full[4:, 3]).min() > 0.04  # the loop's mismatch went into link 4
    np.testing.assert_allclose(solve(pivots, factors, held=full[:6]), full, atol=1e-9)


def test_held_knots_stay_where_they_are_held() -> None:
    """Holding knot 5 off the solution keeps it there exactly; the later knots follow it."""
    pivots, factors = loop_closure_graph()
    held = solve(pivots, factors)[:6]
    held[5, 4] += 0.01  # 1 cm along y
    delta = solve(pivots, factors, held=held)
    np.testing.assert_array_equal(delta[:6], held)
    assert delta[6, 4] > 0.005


def _poses(
    corrections: list[SweepCorrection], odom: LidarOdometry, stamps_ns: np.ndarray
) -> np.ndarray:
    return np.stack(
        [
            c.corrections_at(int(t))[0] @ odom.heading.at(int(t))[0]
            for c, t in zip(corrections, stamps_ns, strict=True)
        ]
    )


def test_a_live_re_solve_is_tam_process_hindsight_and_leaves_the_forward_pass() -> None:
    """Over the whole flight (window ≥ sweeps) the live re-solve is ``tam process``'s pose graph
    (without re-leveling): the corridor's drift goes back where it came in. The live odometry's
    own corrections — its map, its next prediction, ``/tam/pose`` — stay the forward pass's."""
    config = TamConfig.model_validate(NO_RELEVELING)
    offline, knots, _ = fly_the_corridor(config, keep_all=True)
    live, live_knots, _ = fly_the_corridor(config, keep_all=False)
    np.testing.assert_array_equal(live_knots, knots)
    forward = live.corrected_poses(knots)
    x_true = corridor_truth(knots)[:, 0, 3]
    assert np.abs(forward[:, 0, 3] - x_true).max() > 0.08  # the drift got in

    smoothing = live.smooth_recent()
    assert smoothing is not None and smoothing.start == 0
    assert len(smoothing.corrections) == knots.size
    np.testing.assert_array_equal(live.corrected_poses(knots), forward)
    assert offline.smooth() > 5
    smoothed = _poses(smoothing.corrections, live, knots)
    moved = se3.relative(offline.corrected_poses(knots), smoothed)
    assert np.linalg.norm(moved[:, :3, 3], axis=1).max() < 1e-9
    assert np.abs(smoothed[:, 0, 3] - x_true).max() < 0.02


def test_a_short_window_holds_the_older_knots_where_it_left_them() -> None:
    """Re-solving every 3 sweeps over the newest 6, as the flight goes: a knot that left the
    window keeps the move of the last re-solve that had it, the matches on held knots only are
    let go, and the result is not the whole flight's solve."""
    config = TamConfig.model_validate({**NO_RELEVELING, "mapping": {"live_smoothing_window": 6}})
    odom, _, runs = fly_the_corridor(config, keep_all=False, smooth_every=3)
    assert len(runs) >= 4 and runs[-1].start > 0
    for before, after in itertools.pairwise(runs):
        np.testing.assert_array_equal(after.moves[: after.start], before.moves[: after.start])
        assert len(after.moves) == len(before.moves) + 3
    assert all(t.last_node >= runs[-1].start for t in odom._graph_terms)
    whole, _, _ = fly_the_corridor(TamConfig.model_validate(NO_RELEVELING), keep_all=False)
    everything = whole.smooth_recent()
    assert everything is not None
    assert np.abs(runs[-1].moves - everything.moves[: len(runs[-1].moves)]).max() > 1e-4
