"""The per-sweep correction between knots, and past its knot as the live ``/tam/pose`` uses it."""

from __future__ import annotations

import numpy as np

from agent.odometry.motion_model import SweepCorrection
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
