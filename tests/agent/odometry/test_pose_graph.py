"""Pose-graph smoothing: the algebra on hand-made graphs, and the factors a real solve records."""

from __future__ import annotations

import numpy as np
import pytest

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry import pose_graph
from agent.odometry.config import MappingConfig, TamConfig
from agent.odometry.pose_graph import FIXED_TARGET, GraphFactor, solve, twist_transport
from agent.odometry.tracker import LidarOdometry
from shared import se3
from tests.agent.odometry.corridor import fly_the_corridor, x_error_m
from tests.agent.odometry.room import START_NS, T_BASE_MOUNT, simulate_scans
from tests.agent.odometry.test_odometry import ro, truth

STRONG = 1e6
"""Information of a well-fixed translation (1/m²: σ = 1 mm)..."""
STRONG_ROTATION = 1e9
"""...and rotation (1/rad²: thousands of points metres away fix it to ~0.002°)."""
WEAK = 1e2


def _move(twist: np.ndarray, pivot: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A small rigid move ``(ω, v)`` about ``pivot`` to first order."""
    return points + np.cross(twist[:3], points - pivot) + twist[3:]


def test_twist_transport_is_the_same_move_about_another_pivot() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=3) * 10, rng.normal(size=3) * 10
    twist = rng.normal(size=6) * 1e-3
    points = rng.normal(size=(20, 3)) * 5
    moved_b = _move(twist_transport(a, b) @ twist, b, points)
    np.testing.assert_allclose(moved_b, _move(twist, a, points), atol=1e-12)


def _link(k: int, pivots: np.ndarray, H: np.ndarray, z_min: np.ndarray) -> GraphFactor:
    """Knot ``k`` relative to ``k − 1``: cheapest at the relative move ``z_min``."""
    A = twist_transport(pivots[k - 1], pivots[k])
    return GraphFactor((k, k - 1), (np.eye(6), -A), H, -H @ z_min)


LOOP_OFFSET = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.0])


def loop_closure_graph() -> tuple[np.ndarray, list[GraphFactor]]:
    """Ten knots round a loop, link 4 weak in x, the last knot matched :data:`LOOP_OFFSET` off
    the first."""
    angles = np.linspace(0.0, 1.8 * np.pi, 10)
    pivots = np.column_stack([20 * np.cos(angles), 20 * np.sin(angles), np.full(10, 3.0)])
    strong = np.diag([STRONG_ROTATION] * 3 + [STRONG] * 3)
    weak_x = strong.copy()
    weak_x[3, 3] = WEAK
    factors = [_link(k, pivots, weak_x if k == 4 else strong, np.zeros(6)) for k in range(1, 10)]
    A = twist_transport(pivots[0], pivots[9])
    factors.append(GraphFactor((9, 0), (np.eye(6), -A), strong, -strong @ LOOP_OFFSET))
    return pivots, factors


@pytest.mark.parametrize("dense_max", [pose_graph.DENSE_MAX_UNKNOWNS, 0])
def test_a_loop_closure_goes_into_the_weak_link(
    dense_max: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ten knots round a loop; link 4 barely fixes x (a scene with nothing facing along x). The
    last knot matched the first and says it is 5 cm off in x: the whole 5 cm goes into link 4,
    the knots before it stay, the ones after it move. Dense and sparse solves alike."""
    monkeypatch.setattr(pose_graph, "DENSE_MAX_UNKNOWNS", dense_max)
    pivots, factors = loop_closure_graph()
    delta = solve(pivots, factors)
    np.testing.assert_allclose(delta[:4], 0.0, atol=1e-4)
    np.testing.assert_allclose(delta[4:], np.broadcast_to(LOOP_OFFSET, (6, 6)), atol=1e-4)


def test_a_consistent_graph_stays_put() -> None:
    """A graph whose factors all sit at their minima (converged solves) does not move."""
    rng = np.random.default_rng(2)
    pivots = rng.normal(size=(6, 3)) * 10
    factors = [_link(k, pivots, STRONG * np.eye(6), np.zeros(6)) for k in range(1, 6)]
    factors.append(_link(5, pivots, WEAK * np.eye(6), np.zeros(6)))
    np.testing.assert_allclose(solve(pivots, factors), 0.0, atol=1e-12)


def test_each_sweep_is_a_node_tied_to_what_it_was_matched_against() -> None:
    """Eight sweeps in a room, RO drifting 5 cm/s and 1°/s. Every sweep after the first has the RO
    prior, the motion prior on its rate (from the third), a factor on its predecessor, one per
    keyframe it was matched to (keyframes that exist) and one on the floor; and since every factor
    comes from a converged solve and the rate barely changes, re-solving the graph moves no knot
    by more than a fraction of a millimetre."""
    scans, enc_t, enc_raw = simulate_scans(truth, 330, noise_m=0.005, seed=3)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig(mapping=MappingConfig(loop_smoothing=True))
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, 9_000_000_000, 10_000_000)
    odom.ro.append(ro_t, ro(ro_t, drift_from_ns=START_NS))
    for sweep in (s for scan in scans for s in assembler.add_scan(scan)):
        if odom.ready_for(sweep):
            odom.process(sweep)
    knots = np.array([c.t1_ns for c in odom.corrections])
    assert knots.size >= 7
    assert odom._map is not None
    keyframe_nodes = {k.node for k in odom._map.keyframes}
    assert len(keyframe_nodes) >= 2
    for node in range(1, knots.size):
        mine = [f for f in odom._graph if f.nodes[0] == node]
        assert [f.nodes for f in mine if len(f.nodes) == 2] == [(node, node - 1)]  # RO prior
        rate = [f.nodes for f in mine if len(f.nodes) == 3 and f.H.shape == (6, 6)]
        assert rate == ([(node, node - 1, node - 2)] if node >= 2 else [])  # motion prior
        data = [f for f in mine if f.H.shape == (12, 12)]
        targets = [f.nodes[2] for f in data]
        assert all(f.nodes[1] == node - 1 for f in mine)
        assert targets[0] == node - 1 and targets[-1] == FIXED_TARGET  # previous ... floor
        assert set(targets[1:-1]) <= keyframe_nodes - {node - 1}
    before = odom.corrected_poses(knots)
    assert odom.smooth() == 0
    moved = se3.relative(before, odom.corrected_poses(knots))
    assert np.linalg.norm(moved[:, :3, 3], axis=1).max() < 5e-4
    assert np.degrees(se3.rotation_angle_rad(moved)).max() < 0.02
    # A wrong match that would throw a knot metres away: the forward pass is kept, with a warning
    smoothed = odom.corrected_poses(knots)
    bogus = np.zeros(6)
    bogus[3] = -1e9
    odom._graph.append(GraphFactor((3,), (np.eye(6),), STRONG * np.eye(6), bogus))
    assert odom.smooth() == 0
    np.testing.assert_array_equal(odom.corrected_poses(knots), smoothed)


def test_a_drift_taken_in_a_corridor_goes_back_where_it_came_in() -> None:
    """Down a corridor nothing fixes x once the end wall is out of range, so a drift that starts
    there gets into the forward pass until the drone is back and snaps onto the first keyframes:
    the rate prior must not hold that snap back. In hindsight the snap is spread back over the
    sweeps that let the drift in."""
    odom, knots, _ = fly_the_corridor(TamConfig())
    forward_err_m = x_error_m(odom, knots)
    assert forward_err_m.max() > 0.08  # the drift really got in...
    assert forward_err_m[-1] < 0.01  # ...and the loop closed
    assert odom.smooth() > 5
    assert x_error_m(odom, knots).max() < 0.02


@pytest.mark.parametrize(("rate_prior_sigma_m", "max_err_m"), [(0.0, 0.2), (0.005, 0.01)])
def test_a_steady_drift_is_carried_through_the_corridor(
    rate_prior_sigma_m: float, max_err_m: float
) -> None:
    """RO off at a steady 1.5 cm/s (a velocity bias): where nothing fixes x the forward pass
    carries on the correction's rate the end wall measured and takes in no drift; without the
    rate prior (the thesis) it keeps RO's motion there, 12 cm of drift."""
    config = TamConfig.model_validate({"matching": {"rate_prior_sigma_m": rate_prior_sigma_m}})
    odom, knots, _ = fly_the_corridor(config, lambda t_s: 0.015 * t_s)
    forward_err_m = x_error_m(odom, knots)
    assert forward_err_m.max() < max_err_m
    if rate_prior_sigma_m == 0.0:
        assert forward_err_m.max() > 0.08
