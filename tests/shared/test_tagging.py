"""Pose tagging of inspection images: qualities, interpolation, extrapolation, retagging."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared import camera, se3, tagging
from shared.timeutil import NS_PER_S

T0_NS = 1_767_225_600 * NS_PER_S
POSE_PERIOD_NS = 20_000_000  # 50 Hz
T_BASE_CAMERA = camera.camera_mount()

_unit = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
quaternions = arrays(np.float64, 4, elements=_unit).filter(lambda q: np.linalg.norm(q) > 0.1)
translations = arrays(np.float64, 3, elements=st.floats(-50.0, 50.0, allow_nan=False))


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    return se3.from_translation_quaternion(draw(translations), draw(quaternions))


def _track(n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """A drone flying 1 m/s along x while yawing 20°/s, posed at 50 Hz."""
    stamps = T0_NS + np.arange(n, dtype=np.int64) * POSE_PERIOD_NS
    t_s = (stamps - T0_NS) / NS_PER_S
    yaw = np.radians(20.0) * t_s
    rotvec = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), yaw], axis=1)
    xyz = np.stack([t_s, np.zeros_like(t_s), np.full_like(t_s, 5.0)], axis=1)
    return stamps, se3.from_rotvec_translation(rotvec, xyz)


@given(poses(), poses(), st.floats(0.0, 1.0))
def test_interpolated_tag_between_two_poses_is_slerp_times_mount(
    A: np.ndarray, B: np.ndarray, alpha: float
) -> None:
    stamps = np.array([T0_NS, T0_NS + 400_000_000])
    t = T0_NS + round(alpha * 400_000_000)
    tag = tagging.tag_image(stamps, np.stack([A, B]), t, T_BASE_CAMERA)
    assert tag.quality == tagging.INTERPOLATED
    assert tag.gap_s == pytest.approx(0.4) or tag.gap_s == 0.0
    exact_alpha = (t - T0_NS) / 400_000_000
    expected = se3.compose(se3.interpolate(A, B, exact_alpha), T_BASE_CAMERA)
    assert tag.T_odom_camera is not None
    np.testing.assert_allclose(tag.T_odom_camera, expected, atol=1e-7)


@given(poses(), poses())
def test_tag_at_a_pose_stamp_is_that_pose_times_the_mount(A: np.ndarray, B: np.ndarray) -> None:
    stamps = np.array([T0_NS, T0_NS + POSE_PERIOD_NS])
    for stamp, T in zip(stamps, (A, B), strict=True):
        tag = tagging.tag_image(stamps, np.stack([A, B]), int(stamp), T_BASE_CAMERA)
        assert tag.T_odom_camera is not None
        np.testing.assert_allclose(tag.T_odom_camera, se3.compose(T, T_BASE_CAMERA), atol=1e-9)


@given(poses(), poses(), st.floats(0.0, 1.0))
def test_quaternion_sign_of_the_input_does_not_change_the_tag(
    A: np.ndarray, B: np.ndarray, alpha: float
) -> None:
    t_a, q_a = se3.to_translation_quaternion(A)
    A_flipped = se3.from_translation_quaternion(t_a, -q_a)
    stamps = np.array([T0_NS, T0_NS + POSE_PERIOD_NS])
    t = T0_NS + round(alpha * POSE_PERIOD_NS)
    one = tagging.tag_image(stamps, np.stack([A, B]), t, T_BASE_CAMERA)
    two = tagging.tag_image(stamps, np.stack([A_flipped, B]), t, T_BASE_CAMERA)
    assert one.T_odom_camera is not None and two.T_odom_camera is not None
    np.testing.assert_allclose(one.T_odom_camera, two.T_odom_camera, atol=1e-7)


@given(st.integers(0, 98 * POSE_PERIOD_NS))
def test_interpolation_error_on_a_smooth_flight_is_far_below_the_budget(offset_ns: int) -> None:
    stamps, T = _track()
    t = T0_NS + offset_ns
    tag = tagging.tag_image(stamps, T, t, T_BASE_CAMERA)
    t_s = offset_ns / NS_PER_S
    truth = se3.compose(
        se3.from_rotvec_translation([0.0, 0.0, math.radians(20.0) * t_s], [t_s, 0.0, 5.0]),
        T_BASE_CAMERA,
    )
    assert tag.quality == tagging.INTERPOLATED
    assert tag.gap_s == pytest.approx(0.02) or tag.gap_s == 0.0
    assert tag.T_odom_camera is not None
    delta = se3.relative(truth, tag.T_odom_camera)
    assert np.linalg.norm(delta[:3, 3]) < 1e-3  # lerp of a straight line: exact up to yaw arc
    assert math.degrees(float(se3.rotation_angle_rad(delta))) < 1e-6


def test_after_the_last_pose_the_tag_is_extrapolated_at_constant_velocity() -> None:
    stamps, T = _track()
    t = int(stamps[-1]) + 200_000_000
    tag = tagging.tag_image(stamps, T, t, T_BASE_CAMERA)
    assert tag.quality == tagging.EXTRAPOLATED
    assert tag.extrapolated_s == pytest.approx(0.2)
    assert tag.T_odom_camera is not None
    base = se3.compose(tag.T_odom_camera, se3.invert(T_BASE_CAMERA))
    t_s = (t - T0_NS) / NS_PER_S
    np.testing.assert_allclose(base[:3, 3], [t_s, 0.0, 5.0], atol=1e-6)
    before = tagging.tag_image(stamps, T, int(stamps[0]) - 100_000_000, T_BASE_CAMERA)
    assert before.quality == tagging.EXTRAPOLATED
    assert before.extrapolated_s == pytest.approx(0.1)


def test_a_gap_in_the_poses_is_not_interpolated_across() -> None:
    stamps = np.array([T0_NS, T0_NS + 3 * NS_PER_S])
    T = np.stack([se3.identity(), se3.from_rotvec_translation([0, 0, 0], [30.0, 0, 0])])
    near_first = tagging.tag_image(stamps, T, T0_NS + 300_000_000, T_BASE_CAMERA)
    assert near_first.quality == tagging.EXTRAPOLATED
    assert near_first.T_odom_camera is not None
    np.testing.assert_allclose(near_first.T_odom_camera, T_BASE_CAMERA, atol=1e-12)  # held
    middle = tagging.tag_image(stamps, T, T0_NS + 1_500_000_000, T_BASE_CAMERA)
    assert middle.quality == tagging.UNTAGGED
    assert middle.reason == tagging.REASON_NO_POSE
    assert middle.T_odom_camera is None


def test_untagged_reasons() -> None:
    stamps, T = _track()
    far = int(stamps[-1]) + NS_PER_S
    assert tagging.tag_image(stamps, T, far, T_BASE_CAMERA).reason == tagging.REASON_NO_POSE
    offline = tagging.tag_image(stamps, T, far, T_BASE_CAMERA, drone_offline=True)
    assert offline.reason == tagging.REASON_OFFLINE
    no_clock = tagging.tag_image(stamps, T, int(stamps[5]), T_BASE_CAMERA, clock_known=False)
    assert (no_clock.quality, no_clock.reason) == (tagging.UNTAGGED, tagging.REASON_CLOCK_UNKNOWN)
    none = tagging.tag_image(stamps, T, None, T_BASE_CAMERA)
    assert none.reason == tagging.REASON_NO_EXPOSURE
    empty = tagging.tag_image(np.zeros(0, np.int64), np.zeros((0, 4, 4)), T0_NS, T_BASE_CAMERA)
    assert empty.reason == tagging.REASON_NO_POSE


def test_retag_against_a_better_trajectory_reports_the_change() -> None:
    stamps, T = _track()
    t = int(stamps[40]) + 7_000_000
    drifted = T.copy()
    drifted[:, 0, 3] += 0.25
    before = tagging.tag_image(stamps, drifted, t, T_BASE_CAMERA)
    change = tagging.retag(before, stamps, T, T_BASE_CAMERA)
    assert change.changed
    assert change.moved_m == pytest.approx(0.25, abs=1e-9)
    assert change.turned_deg == pytest.approx(0.0, abs=1e-6)
    same = tagging.retag(change.tag, stamps, T, T_BASE_CAMERA)
    assert not same.changed
    lost = tagging.tag_image(stamps[:10], T[:10], t, T_BASE_CAMERA)
    assert lost.quality == tagging.UNTAGGED
    found = tagging.retag(lost, stamps, T, T_BASE_CAMERA)
    assert (found.previous_quality, found.tag.quality) == (tagging.UNTAGGED, tagging.INTERPOLATED)
    assert found.moved_m is None


@given(
    poses(),
    st.floats(0.0, 0.5),
    st.sampled_from([tagging.INTERPOLATED, tagging.EXTRAPOLATED, tagging.UNTAGGED]),
)
def test_tag_dict_round_trip(T: np.ndarray, gap_s: float, quality: tagging.Quality) -> None:
    if quality == tagging.UNTAGGED:
        tag = tagging.untagged(T0_NS, tagging.REASON_OFFLINE)
    else:
        tag = tagging.ImageTag(T0_NS + 17, quality, T, gap_s=gap_s)
    back = tagging.ImageTag.from_dict(tag.to_dict())
    assert (back.stamp_ns, back.quality, back.reason, back.gap_s) == (
        tag.stamp_ns,
        tag.quality,
        tag.reason,
        tag.gap_s,
    )
    if tag.T_odom_camera is None:
        assert back.T_odom_camera is None
    else:
        assert back.T_odom_camera is not None
        np.testing.assert_allclose(back.T_odom_camera, tag.T_odom_camera, atol=1e-9)


def test_malformed_tag_records_are_refused() -> None:
    with pytest.raises(tagging.TaggingError):
        tagging.ImageTag.from_dict({"quality": "great"})
    with pytest.raises(tagging.TaggingError):
        tagging.ImageTag.from_dict({"quality": "interpolated", "position": None})
    with pytest.raises(tagging.TaggingError):
        tagging.ImageTag.from_dict({"quality": "untagged", "position": [1, 2]})
