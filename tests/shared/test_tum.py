"""TUM text format: round trip, agreement with evo's reader and writer, one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface

from shared import se3
from shared.tum import TumFormatError, format_tum, parse_tum

EPOCH_NS = 1_700_000_000_123_456_789


def _trajectory(n: int = 50) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    stamps = EPOCH_NS + np.cumsum(rng.integers(5_000_000, 15_000_000, n)).astype(np.int64)
    T = se3.from_rotvec_translation(rng.normal(0, 1.0, (n, 3)), rng.normal(0, 50.0, (n, 3)))
    return stamps, T


def test_round_trip_keeps_nanosecond_stamps_and_poses() -> None:
    stamps, T = _trajectory()
    stamps_back, T_back = parse_tum(format_tum(stamps, T), source="mem")
    np.testing.assert_array_equal(stamps_back, stamps)
    np.testing.assert_allclose(T_back, T, atol=2e-8)


def test_evo_reads_our_file_identically(tmp_path: Path) -> None:
    stamps, T = _trajectory()
    path = tmp_path / "traj.tum"
    path.write_text(format_tum(stamps, T))
    traj = file_interface.read_tum_trajectory_file(str(path))
    np.testing.assert_allclose(traj.timestamps, stamps / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(traj.poses_se3), T, atol=2e-8)


def test_we_read_evos_file_identically(tmp_path: Path) -> None:
    stamps, T = _trajectory()
    t, q = se3.to_translation_quaternion(T)
    traj = PoseTrajectory3D(t, se3.quat_xyzw_to_wxyz(q), stamps / 1e9)
    path = tmp_path / "evo.tum"
    file_interface.write_tum_trajectory_file(str(path), traj)
    stamps_back, T_back = parse_tum(path.read_text(), source="evo.tum")
    # evo writes float seconds: ~0.2 µs resolution at epoch magnitudes.
    np.testing.assert_allclose(stamps_back, stamps, rtol=0, atol=1_000)
    np.testing.assert_allclose(T_back, T, atol=1e-12)


def test_comments_blank_lines_and_unnormalised_quaternions() -> None:
    text = "# header\n\n1.5 1 2 3 0 0 0 2\n   \n2.0 0 0 0 0 0 1 1\n"
    stamps, T = parse_tum(text)
    np.testing.assert_array_equal(stamps, [1_500_000_000, 2_000_000_000])
    np.testing.assert_allclose(T[0], se3.from_rotvec_translation([0, 0, 0], [1, 2, 3]))
    assert se3.rotation_angle_rad(T[1]) == pytest.approx(np.pi / 2)


def test_empty_text_gives_no_poses() -> None:
    stamps, T = parse_tum("# nothing here\n")
    assert stamps.shape == (0,) and T.shape == (0, 4, 4)


@pytest.mark.parametrize(
    ("bad_line", "reason"),
    [
        ("3.0 0 0 0 0 0 1", "expected 8 columns"),
        ("3.0 0 0 0 0 0 0 1 9", "expected 8 columns"),
        ("3.0 0 0 x 0 0 0 1", "not a number"),
        ("abc 0 0 0 0 0 0 1", "not a number"),
        ("3.0 0 nan 0 0 0 0 1", "NaN"),
        ("nan 0 0 0 0 0 0 1", "not a number"),
        ("3.0 0 0 0 0 0 0 0", "zero-norm quaternion"),
        ("2.0 0 0 0 0 0 0 1", "does not increase"),
        ("1.0 0 0 0 0 0 0 1", "does not increase"),
    ],
)
def test_malformed_line_names_source_and_line(bad_line: str, reason: str) -> None:
    text = f"# header\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n{bad_line}\n"
    with pytest.raises(TumFormatError) as excinfo:
        parse_tum(text, source="est.tum")
    message = str(excinfo.value)
    assert message.startswith("est.tum:4: ")
    assert reason in message
    assert "\n" not in message


def test_the_first_bad_line_is_reported() -> None:
    text = "1.0 0 0 0 0 0 0 1\n2.0 0 0 inf 0 0 0 1\n3.0 0 0 0 0 0 0\n"
    with pytest.raises(TumFormatError, match=r"^x:2: NaN or infinite"):
        parse_tum(text, source="x")
    text = "1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 0\n"
    with pytest.raises(TumFormatError, match=r"^x:2: timestamp does not increase"):
        parse_tum(text, source="x")
