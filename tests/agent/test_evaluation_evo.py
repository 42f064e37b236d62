"""Our APE/RPE equal evo's on the same two .tum files (evo is a test-only dependency)."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics, sync
from evo.core.metrics import PoseRelation, StatisticsType, Unit
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

from agent.evaluation import associate, evaluate_files, rpe
from shared import se3
from shared.tum import format_tum, parse_tum

EPOCH_NS = 1_700_000_000_000_000_000
RATE_HZ = 100
PERIOD_NS = 1_000_000_000 // RATE_HZ
GT_POSES = 6_100  # 61 s
EST_START_NS = EPOCH_NS + 300_000_000 + 3_000_000  # starts later and 3 ms off the GT grid
EST_POSES = 6_000  # 60 s
JITTER_NS = 1_000_000
DELTA_S = 1.0
DELTA_FRAMES = 100  # DELTA_S at RATE_HZ, evo's frame-based delta
MATCH_TOL = 1e-6
TRANS = PoseRelation.translation_part
ROT_DEG = PoseRelation.rotation_angle_deg


def _true_pose(stamps_ns: np.ndarray) -> np.ndarray:
    """A smooth hangar-like flight: loops in x/y, bobbing z, turning yaw, small roll/pitch."""
    t = (stamps_ns - EPOCH_NS) / 1e9
    xyz = np.stack([5 * np.sin(0.2 * t), 3 * np.cos(0.15 * t) - 3, 1.5 + 0.5 * np.sin(0.3 * t)], 1)
    rpy = np.stack([0.05 * np.sin(0.7 * t), 0.08 * np.cos(0.5 * t), 0.1 * t + np.sin(0.2 * t)], 1)
    R = Rotation.from_euler("xyz", rpy).as_matrix()
    return se3.from_rotation_translation(R, xyz)


def _drifting_estimate(stamps_ns: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Truth with a random walk in translation and yaw (in odom) plus a little white noise."""
    n = stamps_ns.size
    walk_xyz = np.cumsum(rng.normal(0.0, 0.002, (n, 3)), axis=0)
    walk_yaw = np.cumsum(rng.normal(0.0, np.radians(0.01), n))
    T_drift = se3.from_rotvec_translation(
        np.stack([0 * walk_yaw, 0 * walk_yaw, walk_yaw], 1), walk_xyz
    )
    T_noise = se3.from_rotvec_translation(
        rng.normal(0, 0.001, (n, 3)), rng.normal(0, 0.005, (n, 3))
    )
    return se3.compose(se3.compose(T_drift, _true_pose(stamps_ns)), T_noise)


@dataclass
class Files:
    gt: Path
    est: Path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Files:
    rng = np.random.default_rng(42)
    gt_stamps = EPOCH_NS + PERIOD_NS * np.arange(GT_POSES, dtype=np.int64)
    jitter = rng.integers(-JITTER_NS, JITTER_NS, EST_POSES)
    # Last sample at the top of the jitter range, so "t_i + delta within the data" (ours) and
    # "i + 100 < N" (evo's frames) agree on the last pair.
    jitter[-1] = JITTER_NS
    est_stamps = EST_START_NS + PERIOD_NS * np.arange(EST_POSES, dtype=np.int64) + jitter
    folder = tmp_path_factory.mktemp("traj")
    out = Files(gt=folder / "gt.tum", est=folder / "est.tum")
    out.gt.write_text(format_tum(gt_stamps, _true_pose(gt_stamps)))
    out.est.write_text(format_tum(est_stamps, _drifting_estimate(est_stamps, rng)))
    return out


def _evo_synced(files: Files) -> tuple[PoseTrajectory3D, PoseTrajectory3D]:
    ref = file_interface.read_tum_trajectory_file(str(files.gt))
    est = file_interface.read_tum_trajectory_file(str(files.est))
    return sync.associate_trajectories(ref, est, max_diff=0.01)


def _evo_stats(metric: metrics.PE) -> dict[str, float]:
    return {
        name: metric.get_statistic(kind)
        for name, kind in (
            ("rmse", StatisticsType.rmse),
            ("mean", StatisticsType.mean),
            ("median", StatisticsType.median),
            ("max", StatisticsType.max),
        )
    }


def _evo_ape(ref: PoseTrajectory3D, est: PoseTrajectory3D, relation: PoseRelation) -> dict:
    metric = metrics.APE(relation)
    metric.process_data((ref, est))
    return _evo_stats(metric)


def _evo_rpe(
    ref: PoseTrajectory3D, est: PoseTrajectory3D, relation: PoseRelation, all_pairs: bool
) -> dict:
    metric = metrics.RPE(relation, DELTA_FRAMES, Unit.frames, all_pairs=all_pairs)
    metric.process_data((ref, est))
    return _evo_stats(metric)


def _assert_same(ours: object, evo: dict[str, float]) -> None:
    for name, value in evo.items():
        assert getattr(ours, name) == pytest.approx(value, abs=MATCH_TOL), name


def test_association_matches_evo(files: Files) -> None:
    ref, est = _evo_synced(files)
    gt_stamps, _ = parse_tum(files.gt.read_text())
    est_stamps, _ = parse_tum(files.est.read_text())
    match = associate(gt_stamps, est_stamps)
    assert match.count == ref.num_poses == EST_POSES
    np.testing.assert_allclose(gt_stamps[match.gt_idx] / 1e9, ref.timestamps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(est_stamps[match.est_idx] / 1e9, est.timestamps, rtol=0, atol=1e-6)


def test_ape_and_rpe_equal_evo(files: Files) -> None:
    report = evaluate_files(files.gt.read_text(), files.est.read_text(), DELTA_S)
    ref, est = _evo_synced(files)
    est_se3 = copy.deepcopy(est)
    est_se3.align(ref, correct_scale=False)
    est_origin = copy.deepcopy(est)
    est_origin.align_origin(ref)

    _assert_same(report.ape_se3.translation_m, _evo_ape(ref, est_se3, TRANS))
    _assert_same(report.ape_se3.rotation_deg, _evo_ape(ref, est_se3, ROT_DEG))
    _assert_same(report.ape_origin.translation_m, _evo_ape(ref, est_origin, TRANS))
    _assert_same(report.ape_origin.rotation_deg, _evo_ape(ref, est_origin, ROT_DEG))
    _assert_same(report.rpe.translation_m, _evo_rpe(ref, est, TRANS, False))
    _assert_same(report.rpe.rotation_deg, _evo_rpe(ref, est, ROT_DEG, False))
    assert report.rpe.translation_m.count == EST_POSES // DELTA_FRAMES - 1
    # The drift is large enough for the numbers to mean something.
    assert report.ape_origin.translation_m.rmse > report.ape_se3.translation_m.rmse > 0.05


def test_overlapping_rpe_pairs_equal_evo_all_pairs(files: Files) -> None:
    gt_stamps, T_gt = parse_tum(files.gt.read_text())
    est_stamps, T_est = parse_tum(files.est.read_text())
    match = associate(gt_stamps, est_stamps)
    ours = rpe(est_stamps[match.est_idx], T_gt[match.gt_idx], T_est[match.est_idx], all_pairs=True)
    ref, est = _evo_synced(files)
    _assert_same(ours.translation_m, _evo_rpe(ref, est, TRANS, True))
    _assert_same(ours.rotation_deg, _evo_rpe(ref, est, ROT_DEG, True))
    assert ours.translation_m.count == EST_POSES - DELTA_FRAMES
