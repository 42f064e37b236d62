"""The per-sweep correction between knots, and past its knot as the live ``/tam/pose`` uses it."""

from __future__ import annotations

import numpy as np
import pytest

from agent.odometry.motion_model import MAX_EXTRAPOLATION, RecentRates, SweepCorrection
from shared import se3

KNOT_NS = 1_000_000_000
XI = np.array([0.0, 0.0, 0.002, 0.01, -0.004, 0.0])
"""Over one knot interval the correction turns 2 mrad about z and shifts 1 cm in x, −4 mm in y."""
PIVOT = np.array([5.0, 2.0, 1.5])


def _correction() -> SweepCorrection:
    return SweepCorrection(0, KNOT_NS, np.eye(4), XI, PIVOT)


def test_the_correction_grows_linearly_and_on_past_its_knot() -> None:
    c = _correction()
    C = c.corrections_at(np.array([0, KNOT_NS // 2, KNOT_NS, 2 * KNOT_NS]))
    np.testing.assert_allclose(C[0], np.eye(4), atol=1e-15)
    angles = np.degrees(se3.rotation_angle_rad(C))
    np.testing.assert_allclose(angles, np.degrees([0.0, 0.001, 0.002, 0.004]), rtol=1e-9)
    np.testing.assert_allclose(C[2] @ np.append(PIVOT, 1.0), np.append(PIVOT + XI[3:], 1.0))


def test_past_the_sweeps_last_beam_the_rotation_holds_and_the_translation_goes_on() -> None:
    """Live, past the sweep's end (1.5 knot intervals): the rotation of that moment, the
    translation still growing at its rate (RO's velocity bias goes on; a turn rate carried on
    made the worst live orientation worse)."""
    c = _correction()
    end_ns = 3 * KNOT_NS // 2
    t = np.array([KNOT_NS, end_ns, 2 * KNOT_NS, 3 * KNOT_NS])
    held = c.corrections_at(t, rotation_held_from_ns=end_ns)
    free = c.corrections_at(t)
    np.testing.assert_allclose(held[:2], free[:2], atol=1e-15)  # up to the sweep's end: the same
    angles = np.degrees(se3.rotation_angle_rad(held))
    np.testing.assert_allclose(angles, np.degrees([0.002, 0.003, 0.003, 0.003]), rtol=1e-9)
    pivot_moved = held[:, :3, :3] @ PIVOT + held[:, :3, 3] - PIVOT
    np.testing.assert_allclose(pivot_moved, np.outer([1.0, 1.5, 2.0, 3.0], XI[3:]), atol=1e-12)
    assert np.degrees(se3.rotation_angle_rad(free[3])) > angles[3] + 0.1  # carried on: 0.006°


def test_past_the_sweeps_end_the_translation_can_go_on_at_another_rate() -> None:
    """``/tam/pose`` carries the latest correction on at the recent sweeps' mean rate: at the
    sweep's own rate that is exactly the held extrapolation; at another, the translation past the
    sweep's end grows at that rate (up to ``MAX_EXTRAPOLATION`` knot intervals), the rotation and
    everything before the end unchanged."""
    c = _correction()
    end_ns = 3 * KNOT_NS // 2
    t = np.array([KNOT_NS // 2, end_ns, 2 * KNOT_NS, 3 * KNOT_NS, 10 * KNOT_NS])
    held = c.corrections_at(t, rotation_held_from_ns=end_ns)
    own = c.corrections_at(t, end_ns, c.translation_rate_m_per_ns)
    np.testing.assert_allclose(own, held, atol=1e-15)
    rate = np.array([0.0, 0.002, 0.0]) / KNOT_NS  # 2 mm per knot interval along y
    other = c.corrections_at(t, end_ns, rate)
    np.testing.assert_allclose(other[:2], held[:2], atol=1e-15)
    np.testing.assert_allclose(other[:, :3, :3], held[:, :3, :3], atol=1e-15)
    past_intervals = np.array([0.0, 0.0, 0.5, 1.5, MAX_EXTRAPOLATION - 1.5])
    up_to_end = c.corrections_at(np.minimum(t, end_ns), rotation_held_from_ns=end_ns)
    np.testing.assert_allclose(
        other[:, :3, 3] - up_to_end[:, :3, 3],
        np.outer(past_intervals, [0.0, 0.002, 0.0]),
        atol=1e-15,
    )


def _at_rate(t0_ns: int, v_per_interval: list[float]) -> SweepCorrection:
    xi = np.array([0.0, 0.0, 0.0, *v_per_interval])
    return SweepCorrection(t0_ns, t0_ns + KNOT_NS, np.eye(4), xi, PIVOT)


def test_recent_rates_average_the_last_sweeps_and_start_again_after_a_gap() -> None:
    """A sweep that snapped 6 cm back onto the map would, carried on at its own rate, jump
    another 6 cm a knot interval later; averaged with the two before it, 2 cm."""
    rates = RecentRates(3)
    steady = [rates.add(_at_rate(k * KNOT_NS, [0.001, 0.0, 0.0])) for k in range(4)]
    np.testing.assert_allclose(steady[-1] * KNOT_NS, [0.001, 0.0, 0.0], atol=1e-15)
    snapped = rates.add(_at_rate(4 * KNOT_NS, [-0.058, 0.0, 0.0]))
    np.testing.assert_allclose(snapped * KNOT_NS, [-0.056 / 3, 0.0, 0.0], atol=1e-15)
    # the odometry restarted: the next correction does not start at the last knot
    restarted = rates.add(_at_rate(20 * KNOT_NS, [0.0, 0.003, 0.0]))
    np.testing.assert_allclose(restarted * KNOT_NS, [0.0, 0.003, 0.0], atol=1e-15)
    single = RecentRates(1)
    single.add(_at_rate(0, [0.001, 0.0, 0.0]))
    last = single.add(_at_rate(KNOT_NS, [0.0, 0.0, 0.004]))
    np.testing.assert_allclose(last * KNOT_NS, [0.0, 0.0, 0.004], atol=1e-15)
    with pytest.raises(ValueError, match="at least one sweep"):
        RecentRates(0)
