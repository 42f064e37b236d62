"""APE/RPE on trajectories whose errors are known by construction, and `tam eval` bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.evaluation import (
    EvaluationError,
    ape,
    associate,
    evaluate,
    rpe,
    rpe_pairs,
    run_eval,
)
from shared import se3
from shared.tum import format_tum

EPOCH_NS = 1_700_000_000_000_000_000
PERIOD_NS = 10_000_000  # 100 Hz
N_POSES = 3_000  # 30 s


def _stamps(n: int = N_POSES, start_ns: int = EPOCH_NS) -> np.ndarray:
    return start_ns + PERIOD_NS * np.arange(n, dtype=np.int64)


def _flight(stamps_ns: np.ndarray) -> np.ndarray:
    t = (stamps_ns - EPOCH_NS) / 1e9
    xyz = np.stack([4 * np.sin(0.3 * t), 2 * np.sin(0.2 * t), 1 + 0.3 * np.cos(0.4 * t)], 1)
    rotvec = np.stack([0.05 * np.sin(t), 0.05 * np.cos(t), 0.2 * t], 1)
    return se3.from_rotvec_translation(rotvec, xyz)


def test_rigidly_moved_estimate_has_no_error() -> None:
    T_gt = _flight(_stamps())
    T_offset = se3.from_rotvec_translation([0.1, -0.2, 1.0], [3.0, -1.0, 0.5])
    T_est = se3.compose(T_offset, T_gt)
    for align in (True, False):
        errors = ape(T_gt, T_est, align=align)
        assert errors.translation_m.max < 1e-9
        assert errors.rotation_deg.max < 1e-6
    assert ape(T_gt, T_est, align=False).translation_m.count == N_POSES
    assert rpe(_stamps(), T_gt, T_est).translation_m.max < 1e-9


def test_constant_velocity_drift_gives_that_rpe_and_growing_ape() -> None:
    drift_m_per_s = 0.01
    stamps = _stamps()
    T_gt = _flight(stamps)
    t_s = (stamps - stamps[0]) / 1e9
    T_drift = se3.from_rotvec_translation(
        np.zeros((N_POSES, 3)), np.outer(t_s, [drift_m_per_s, 0, 0])
    )
    T_est = se3.compose(T_drift, T_gt)
    errors = rpe(stamps, T_gt, T_est, delta_s=1.0)
    assert errors.translation_m.count == 29
    np.testing.assert_allclose(errors.translation_m.max, drift_m_per_s, rtol=1e-9)
    np.testing.assert_allclose(errors.translation_m.rmse, drift_m_per_s, rtol=1e-9)
    assert errors.rotation_deg.max < 1e-6
    unaligned = ape(T_gt, T_est, align=False).translation_m
    assert unaligned.max == pytest.approx(drift_m_per_s * t_s[-1])
    # Alignment may shift and turn, but cannot remove a drift along a curved path entirely.
    assert 0 < ape(T_gt, T_est, align=True).translation_m.rmse < unaligned.rmse


def test_association_tolerates_offsets_and_rejects_far_stamps() -> None:
    gt = _stamps(100)
    est = _stamps(50, EPOCH_NS + 4_000_000)  # 4 ms late
    match = associate(gt, est)
    assert match.count == 50
    np.testing.assert_array_equal(match.gt_idx, np.arange(50))
    assert associate(gt, _stamps(50, EPOCH_NS + 5_000_000)).count == 50  # tie → earlier
    with pytest.raises(EvaluationError, match="no matching timestamps"):
        associate(gt, est, max_diff_s=0.003)
    with pytest.raises(EvaluationError, match="no matching timestamps"):
        associate(gt, _stamps(10, EPOCH_NS + 10**12))


def test_rpe_pairs_skip_gaps_and_never_run_past_the_end() -> None:
    stamps = np.concatenate([_stamps(250), _stamps(300, EPOCH_NS + 10 * 10**9)])  # gap 2.5..10 s
    pairs = rpe_pairs(stamps, 1.0)
    dt_s = (stamps[pairs[:, 1]] - stamps[pairs[:, 0]]) / 1e9
    np.testing.assert_allclose(dt_s, 1.0)
    assert pairs.tolist() == [[0, 100], [100, 200], [250, 350], [350, 450]]
    overlapping = rpe_pairs(stamps, 1.0, all_pairs=True)
    dt_s = (stamps[overlapping[:, 1]] - stamps[overlapping[:, 0]]) / 1e9
    assert np.all(np.abs(dt_s - 1.0) <= 0.1 + 1e-12)
    # 150 + 200 exact pairs, and 10 ending at 2.49 s just before the gap (0.9 s <= dt < 1 s).
    assert overlapping.shape[0] == 150 + 10 + 200


def test_evaluate_reports_counts_and_time_span() -> None:
    gt_stamps = _stamps()
    est_stamps = gt_stamps[500:1500] + 2_000_000
    T_gt = _flight(gt_stamps)
    report = evaluate(gt_stamps, T_gt, est_stamps, _flight(est_stamps))
    assert (report.gt_poses, report.est_poses, report.associated) == (N_POSES, 1000, 1000)
    assert report.start_ns == est_stamps[0] and report.end_ns == est_stamps[-1]
    assert report.duration_s == pytest.approx(9.99)
    assert report.rpe.translation_m.count == 9


def _write(path: Path, stamps: np.ndarray, T: np.ndarray) -> Path:
    path.write_text(format_tum(stamps, T))
    return path


def test_run_eval_prints_the_table(tmp_path: Path) -> None:
    stamps = _stamps()
    T_gt = _flight(stamps)
    T_odom_shift = se3.from_rotvec_translation([0, 0, 0.3], [0.1, 0, 0])
    T_est = se3.compose(T_odom_shift, T_gt)  # a global shift only
    text = run_eval(
        _write(tmp_path / "gt.tum", stamps, T_gt), _write(tmp_path / "est.tum", stamps, T_est), 1.0
    )
    lines = text.splitlines()
    assert lines[0].startswith(f"associated poses: {N_POSES}")
    assert "RMSE m" in lines[1] and "RMSE deg" in lines[1]
    ape_origin = next(line for line in lines if line.startswith("APE (origin-aligned)"))
    assert ape_origin.split()[2:4] == [str(N_POSES), "0.0000"]  # the first pose absorbs the shift
    rpe_row = next(line for line in lines if line.startswith("RPE (1 s)"))
    assert rpe_row.split()[3:5] == ["29", "0.0000"]


@pytest.fixture
def good(tmp_path: Path) -> Path:
    stamps = _stamps(300)
    return _write(tmp_path / "good.tum", stamps, _flight(stamps))


def test_missing_file_is_a_one_line_error(tmp_path: Path, good: Path) -> None:
    missing = tmp_path / "nope.tum"
    with pytest.raises(EvaluationError) as excinfo:
        run_eval(good, missing, 1.0)
    assert str(missing) in str(excinfo.value) and "\n" not in str(excinfo.value)


def test_empty_file_is_a_one_line_error(tmp_path: Path, good: Path) -> None:
    empty = tmp_path / "empty.tum"
    empty.write_text("# only a comment\n")
    with pytest.raises(EvaluationError, match=r"empty\.tum: no poses") as excinfo:
        run_eval(empty, good, 1.0)
    assert "\n" not in str(excinfo.value)


def test_malformed_line_names_file_and_line(tmp_path: Path, good: Path) -> None:
    lines = good.read_text().splitlines()
    lines[5] = "1700000000.05 1 2 3 0 0 0"  # 7 columns on line 6
    bad = tmp_path / "bad.tum"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(EvaluationError) as excinfo:
        run_eval(good, bad, 1.0)
    message = str(excinfo.value)
    assert message.startswith(f"{bad}:6: expected 8 columns")
    assert "\n" not in message


def test_too_short_for_the_delta_is_an_error(good: Path) -> None:
    with pytest.raises(EvaluationError, match="no pose pairs 10 s apart"):
        run_eval(good, good, 10.0)


def test_origin_aligned_ape_is_the_thesis_absolute_error() -> None:
    """Thesis eq. 11-5: E_t = (OT_0⁻¹ OT_t)⁻¹ (P_0⁻¹ P_t)."""
    rng = np.random.default_rng(3)
    T_gt = _flight(_stamps(200))
    T_est = se3.compose(
        T_gt,
        se3.from_rotvec_translation(rng.normal(0, 0.02, (200, 3)), rng.normal(0, 0.1, (200, 3))),
    )
    E = se3.relative(se3.relative(T_gt[0], T_gt), se3.relative(T_est[0], T_est))
    errors = ape(T_gt, T_est, align=False)
    trans_m = np.linalg.norm(E[:, :3, 3], axis=1)
    assert errors.translation_m.rmse == pytest.approx(np.sqrt(np.mean(trans_m**2)), rel=1e-12)
    assert errors.rotation_deg.max == pytest.approx(np.degrees(se3.rotation_angle_rad(E)).max())


def test_a_hover_still_gets_origin_aligned_ape_and_rpe(tmp_path: Path) -> None:
    """A drone holding still: no rotation can be fitted to its positions (as evo refuses), so
    the SE(3)-aligned row says n/a while the origin-aligned APE and the RPE are reported."""
    stamps = _stamps(1000)
    T_gt = np.repeat(se3.from_rotvec_translation([0, 0, 0.4], [1.0, 2.0, 1.5])[None], 1000, 0)
    drift = np.outer((stamps - stamps[0]) / 1e9, [0.01, 0, 0])
    T_est = se3.compose(se3.from_rotvec_translation(np.zeros((1000, 3)), drift), T_gt)
    report = evaluate(stamps, T_gt, stamps, T_est)
    assert report.ape_se3 is None
    assert report.ape_origin.translation_m.max == pytest.approx(0.0999, abs=1e-3)
    text = run_eval(
        _write(tmp_path / "g.tum", stamps, T_gt), _write(tmp_path / "e.tum", stamps, T_est)
    )
    assert "n/a" in next(line for line in text.splitlines() if line.startswith("APE (SE(3)"))
