"""Property tests of the SE(3) helpers: inverse, composition, interpolation, quaternion sign."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared import se3

TOL = 1e-9

_finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)
quaternions = arrays(np.float64, 4, elements=_finite).filter(lambda q: np.linalg.norm(q) > 0.1)
translations = arrays(
    np.float64, 3, elements=st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)
)


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    return se3.from_translation_quaternion(draw(translations), draw(quaternions))


@given(poses())
def test_pose_times_inverse_is_identity(T: np.ndarray) -> None:
    np.testing.assert_allclose(se3.compose(T, se3.invert(T)), np.eye(4), atol=TOL)
    np.testing.assert_allclose(se3.compose(se3.invert(T), T), np.eye(4), atol=TOL)
    np.testing.assert_allclose(se3.invert(T), np.linalg.inv(T), atol=TOL)


@given(poses(), poses(), poses())
def test_composition_is_associative_and_inverse_reverses_order(
    A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> None:
    left = se3.compose(se3.compose(A, B), C)
    right = se3.compose(A, se3.compose(B, C))
    np.testing.assert_allclose(left, right, atol=1e-7)
    np.testing.assert_allclose(
        se3.invert(se3.compose(A, B)), se3.compose(se3.invert(B), se3.invert(A)), atol=1e-7
    )
    np.testing.assert_allclose(se3.compose(A, se3.relative(A, B)), B, atol=1e-7)


@given(poses(), poses())
def test_interpolation_end_points(T0: np.ndarray, T1: np.ndarray) -> None:
    np.testing.assert_allclose(se3.interpolate(T0, T1, 0.0), T0, atol=1e-9)
    np.testing.assert_allclose(se3.interpolate(T0, T1, 1.0), T1, atol=1e-7)


@given(
    st.floats(min_value=0.0, max_value=3.1, allow_nan=False),
    arrays(np.float64, 3, elements=_finite).filter(lambda v: np.linalg.norm(v) > 0.1),
    translations,
    translations,
)
def test_interpolation_midpoint_is_half_the_angle_and_mean_translation(
    angle: float, axis: np.ndarray, t0: np.ndarray, t1: np.ndarray
) -> None:
    T0 = se3.from_rotvec_translation(np.zeros(3), t0)
    T1 = se3.from_rotvec_translation(axis / np.linalg.norm(axis) * angle, t1)
    mid = se3.interpolate(T0, T1, 0.5)
    assert se3.rotation_angle_rad(mid) == pytest.approx(angle / 2, abs=1e-9)
    np.testing.assert_allclose(mid[:3, 3], (t0 + t1) / 2, atol=1e-9)


@given(translations, quaternions)
def test_quaternion_sign_does_not_change_the_pose_and_round_trips(
    t: np.ndarray, q: np.ndarray
) -> None:
    T = se3.from_translation_quaternion(t, q)
    np.testing.assert_allclose(se3.from_translation_quaternion(t, -q), T, atol=TOL)
    t_back, q_back = se3.to_translation_quaternion(T)
    assert q_back[3] >= 0.0
    q_unit = q / np.linalg.norm(q)
    q_unit = q_unit if q_unit[3] >= 0 else -q_unit
    if abs(q_unit[3]) > 1e-6:  # at w == 0 both signs are canonical
        np.testing.assert_allclose(q_back, q_unit, atol=1e-9)
    np.testing.assert_allclose(t_back, t)
    np.testing.assert_allclose(se3.from_translation_quaternion(t_back, q_back), T, atol=TOL)


@settings(max_examples=25)
@given(st.lists(poses(), min_size=2, max_size=5))
def test_batched_calls_match_one_by_one(T_list: list[np.ndarray]) -> None:
    T = np.stack(T_list)
    np.testing.assert_allclose(se3.invert(T), [se3.invert(x) for x in T_list], atol=TOL)
    t, q = se3.to_translation_quaternion(T)
    assert t.shape == (len(T_list), 3) and q.shape == (len(T_list), 4)
    np.testing.assert_allclose(se3.from_translation_quaternion(t, q), T, atol=TOL)
    assert se3.rotation_angle_rad(T).shape == (len(T_list),)


def test_interpolate_at_between_samples_and_outside() -> None:
    stamps = np.array([1_000_000_000, 2_000_000_000, 4_000_000_000], dtype=np.int64)
    T = np.stack(
        [
            se3.from_rotvec_translation([0, 0, 0], [0, 0, 0]),
            se3.from_rotvec_translation([0, 0, np.pi / 2], [1, 0, 0]),
            se3.from_rotvec_translation([0, 0, np.pi / 2], [1, 2, 0]),
        ]
    )
    out = se3.interpolate_at(stamps, T, [1_500_000_000, 2_000_000_000, 3_000_000_000])
    assert out.shape == (3, 4, 4)
    np.testing.assert_allclose(out[0][:3, 3], [0.5, 0, 0])
    assert se3.rotation_angle_rad(out[0]) == pytest.approx(np.pi / 4)
    np.testing.assert_allclose(out[1], T[1], atol=1e-12)
    np.testing.assert_allclose(out[2][:3, 3], [1, 1, 0])
    with pytest.raises(se3.SE3Error, match="outside"):
        se3.interpolate_at(stamps, T, [4_000_000_001])
    clamped = se3.interpolate_at(stamps, T, [0, 5_000_000_000], clamp=True)
    np.testing.assert_allclose(clamped, T[[0, 2]], atol=1e-12)


def test_zero_quaternion_is_rejected() -> None:
    with pytest.raises(se3.SE3Error):
        se3.from_translation_quaternion([0, 0, 0], [0, 0, 0, 0])


def test_quaternion_order_conversions() -> None:
    q_xyzw = np.array([0.1, 0.2, 0.3, 0.9])
    np.testing.assert_array_equal(se3.quat_xyzw_to_wxyz(q_xyzw), [0.9, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(se3.quat_wxyz_to_xyzw(se3.quat_xyzw_to_wxyz(q_xyzw)), q_xyzw)
