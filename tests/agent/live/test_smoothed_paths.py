"""Which knot intervals a live re-solve sends again as ``/tam/path``, and with which poses."""

from __future__ import annotations

import numpy as np

from agent.live.smoothed_paths import REPUBLISH_MIN_M, SmoothedPaths
from agent.odometry.motion_model import SweepCorrection
from agent.odometry.tracker import RecentSmoothing
from shared import se3

SWEEP_NS = 1_000_000_000
N_KNOTS = 8


def _intervals() -> tuple[list[SweepCorrection], list[tuple[np.ndarray, np.ndarray]]]:
    """Eight forward intervals, knot to knot, flying along x at 1 m/s; RO poses at 5 Hz."""
    corrections, ro = [], []
    for k in range(N_KNOTS):
        t0, t1 = k * SWEEP_NS, (k + 1) * SWEEP_NS
        stamps = np.arange(t0, t1 + 1, SWEEP_NS // 5, dtype=np.int64)
        T_ro = se3.from_rotvec_translation(
            np.zeros((stamps.size, 3)), np.outer(stamps / 1e9, [1.0, 0.0, 0.0])
        )
        pivot = np.array([(k + 1) * 1.0, 0.0, 0.0])
        corrections.append(SweepCorrection(t0, t1, np.eye(4), np.zeros(6), pivot))
        ro.append((stamps, T_ro))
    return corrections, ro


def _translation(v: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = v
    return T


def _smoothing(corrections: list[SweepCorrection], moves: np.ndarray) -> RecentSmoothing:
    """What ``smooth_recent`` returns for knots shifted by ``moves[:, 3:]`` (translations only:
    each interval's correction runs from the shift of its start knot to its end knot's)."""
    moved, v_start = [], np.zeros(3)
    for k, c in enumerate(corrections):
        xi = np.concatenate([np.zeros(3), moves[k, 3:] - v_start])
        moved.append(SweepCorrection(c.t0_ns, c.t1_ns, _translation(v_start), xi, c.pivot))
        v_start = moves[k, 3:]
    return RecentSmoothing(0, moved, moves)


def _remembered() -> tuple[SmoothedPaths, list[SweepCorrection], list]:
    corrections, ro = _intervals()
    paths = SmoothedPaths()
    for c, (stamps, T_ro) in zip(corrections, ro, strict=True):
        paths.remember(c, stamps, T_ro)
    return paths, corrections, ro


def test_only_the_intervals_a_re_solve_moved_go_again_joined_into_one_path() -> None:
    """Knots 3 and 4 moved 2 cm: intervals 3 (ends at knot 3), 4 (3 → 4) and 5 (starts at
    knot 4) go again as one path, knot to knot without a repeated stamp; nothing else does."""
    paths, corrections, ro = _remembered()
    moves = np.zeros((N_KNOTS, 6))
    moves[3:5, 3] = 0.02
    smoothing = _smoothing(corrections, moves)
    [(stamps, T)] = paths.updates(smoothing)
    assert stamps[0] == corrections[3].t0_ns and stamps[-1] == corrections[5].t1_ns
    assert np.all(np.diff(stamps) > 0)
    expected = {}
    for k in (3, 4, 5):
        t, T_ro = ro[k]
        for ti, Ti in zip(t, smoothing.corrections[k].corrections_at(t) @ T_ro, strict=True):
            expected[int(ti)] = Ti  # the later interval's pose at a shared knot
    assert sorted(expected) == stamps.tolist()
    np.testing.assert_allclose(T, np.stack([expected[int(t)] for t in stamps]), atol=1e-12)
    shift = T[:, 0, 3] - stamps / 1e9  # the forward pose flew x = t
    knot_3, knot_4 = (int(np.flatnonzero(stamps == corrections[k].t1_ns)[0]) for k in (3, 4))
    np.testing.assert_allclose(shift[[0, knot_3, knot_4, -1]], [0.0, 0.02, 0.02, 0.0], atol=1e-12)


def test_a_knot_published_once_is_not_sent_again_until_it_moves_past_the_threshold() -> None:
    paths, corrections, _ = _remembered()
    moves = np.zeros((N_KNOTS, 6))
    moves[6, 3] = 0.01
    assert len(paths.updates(_smoothing(corrections, moves))) == 1
    assert paths.updates(_smoothing(corrections, moves)) == []
    moves[6, 3] += 0.5 * REPUBLISH_MIN_M  # a quarter of a millimetre: not worth a retag
    assert paths.updates(_smoothing(corrections, moves)) == []
    moves[6, 3] += REPUBLISH_MIN_M
    [(stamps, _)] = paths.updates(_smoothing(corrections, moves))
    assert stamps[0] == corrections[6].t0_ns and stamps[-1] == corrections[7].t1_ns


def test_two_moved_stretches_go_as_two_paths_and_a_restart_sends_all_again() -> None:
    paths, corrections, _ = _remembered()
    moves = np.zeros((N_KNOTS, 6))
    moves[1, 3] = moves[6, 4] = 0.01
    first, second = paths.updates(_smoothing(corrections, moves))
    assert (first[0][0], first[0][-1]) == (corrections[1].t0_ns, corrections[2].t1_ns)
    assert (second[0][0], second[0][-1]) == (corrections[6].t0_ns, corrections[7].t1_ns)
    paths.restart()  # the first sweep re-deskewed: what was published is forward again
    assert len(paths.updates(_smoothing(corrections, moves))) == 2


def test_an_interval_never_published_is_not_invented() -> None:
    """Intervals before the agent's window (or from before a restart of the agent) have no RO
    poses kept: they are skipped, the rest still go."""
    corrections, ro = _intervals()
    paths = SmoothedPaths()
    for c, (stamps, T_ro) in list(zip(corrections, ro, strict=True))[4:]:
        paths.remember(c, stamps, T_ro)
    moves = np.full((N_KNOTS, 6), 0.0)
    moves[:, 3] = 0.01
    [(stamps, _)] = paths.updates(_smoothing(corrections, moves))
    assert stamps[0] == corrections[4].t0_ns and stamps[-1] == corrections[7].t1_ns
