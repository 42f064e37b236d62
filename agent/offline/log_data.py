"""Load what odometry needs from a raw log into arrays (one pass, decoded with shared.msgs)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from agent.lidar.sweeps import Scan
from agent.offline.errors import OfflineError
from agent.rawlog import RawLogError, RawLogReader
from shared import conversions as conv
from shared import msgs, se3
from shared.timeutil import NS_PER_S
from shared.topics import (
    TOPIC_FC_ODOMETRY,
    TOPIC_GROUND_TRUTH,
    TOPIC_JOINT_STATES,
    TOPIC_SCAN,
    TOPIC_TF_STATIC,
)
from shared.tum import format_tum

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class PoseSeries:
    stamps_ns: IntArray
    T: FloatArray  # (N, 4, 4)

    def __len__(self) -> int:
        return int(self.stamps_ns.size)


def _series(stamps: list[int], poses: list[tuple[float, ...]]) -> PoseSeries:
    """Poses from ``(x, y, z, qx, qy, qz, qw)`` rows, sorted by time, duplicates dropped."""
    if not stamps:
        return PoseSeries(np.empty(0, dtype=np.int64), np.empty((0, 4, 4)))
    t = np.asarray(stamps, dtype=np.int64)
    rows = np.asarray(poses, dtype=np.float64)
    T = se3.from_translation_quaternion(rows[:, :3], rows[:, 3:])
    order = np.argsort(t, kind="stable")
    t, T = t[order], T[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    return PoseSeries(t[keep], T[keep])


@dataclass(slots=True)
class RawLogData:
    """The sensor streams of a raw log, as arrays."""

    path: Path
    zero_angle_rad: float
    T_base_mount: FloatArray
    ro: PoseSeries
    ground_truth: PoseSeries
    encoder_stamps_ns: IntArray
    encoder_raw_rad: FloatArray
    scans: list[Scan] = field(default_factory=list)
    damage: str | None = None

    @property
    def duration_s(self) -> float:
        if not self.scans:
            return 0.0
        return (self.scans[-1].stamp_ns - self.scans[0].stamp_ns) / NS_PER_S


def _pose_row(pose: msgs.Pose) -> tuple[float, ...]:
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def load_poses(path: Path, topic: str) -> PoseSeries:
    """Only the poses of ``/fc/odometry`` or ``/ground_truth/pose`` (for ``tam dump``)."""
    reader = RawLogReader(path)
    if topic not in reader.topics():
        raise RawLogError(f"{path}: no {topic} messages in this log")
    stamps: list[int] = []
    poses: list[tuple[float, ...]] = []
    for _, _, msg in reader.messages([topic], log_time_order=False):
        stamps.append(msg.header.stamp.to_ns())
        poses.append(_pose_row(msg.pose.pose if topic == TOPIC_FC_ODOMETRY else msg.pose))
    return _series(stamps, poses)


def load_raw_log(path: Path, *, zero_angle_rad: float | None = None) -> RawLogData:
    """Read scans, encoder, RO, ground truth and the mount transform. Raises ``RawLogError``.

    θ uses ``zero_angle_rad`` if given, else the log's ``calibration`` metadata, else 0 (warned).
    A damaged log yields what was readable up to the damage (``damage`` says what was lost).
    """
    reader = RawLogReader(path)
    topics = reader.topics()
    for needed in (TOPIC_SCAN, TOPIC_JOINT_STATES, TOPIC_FC_ODOMETRY):
        if needed not in topics:
            raise RawLogError(f"{path}: no {needed} messages: not a TAM raw log")
    damage = reader.damage
    if zero_angle_rad is None:
        zero_angle_rad = reader.zero_angle_rad()
        if zero_angle_rad is None:
            logger.warning("%s has no calibration metadata: zero angle 0 assumed", path)
            zero_angle_rad = 0.0
    T_base_mount: FloatArray | None = None
    ro_t: list[int] = []
    ro_T: list[tuple[float, ...]] = []
    gt_t: list[int] = []
    gt_T: list[tuple[float, ...]] = []
    enc_t: list[int] = []
    enc_p: list[float] = []
    scans: list[Scan] = []
    wanted = [TOPIC_SCAN, TOPIC_JOINT_STATES, TOPIC_FC_ODOMETRY, TOPIC_TF_STATIC]
    if TOPIC_GROUND_TRUTH in topics:
        wanted.append(TOPIC_GROUND_TRUTH)
    try:
        for _topic, _log_ns, msg in reader.messages(wanted, log_time_order=False):
            if isinstance(msg, msgs.LaserScan):
                period_ns = msg.time_increment * NS_PER_S if msg.time_increment > 0 else None
                scan = Scan(msg.header.stamp.to_ns(), msg.ranges)
                if period_ns:
                    scan = Scan(scan.stamp_ns, scan.ranges_m, period_ns)
                scans.append(scan)
            elif isinstance(msg, msgs.JointState):
                if msg.position.size:
                    enc_t.append(msg.header.stamp.to_ns())
                    enc_p.append(float(msg.position[0]))
            elif isinstance(msg, msgs.Odometry):
                ro_t.append(msg.header.stamp.to_ns())
                ro_T.append(_pose_row(msg.pose.pose))
            elif isinstance(msg, msgs.PoseStamped):
                gt_t.append(msg.header.stamp.to_ns())
                gt_T.append(_pose_row(msg.pose))
            elif isinstance(msg, msgs.TFMessage) and T_base_mount is None:
                for tf in msg.transforms:
                    if tf.child_frame_id == conv.FRAME_LASER_MOUNT:
                        T_base_mount = conv.transform_matrix(tf.transform)
    except RawLogError as exc:
        if not scans:
            raise
        damage = str(exc)
    if T_base_mount is None:
        raise RawLogError(f"{path}: no /tf_static base_link → laser_mount transform")
    if len(ro_t) < 2 or len(enc_t) < 2 or len(scans) < 2:
        raise RawLogError(f"{path}: too few scans, encoder or odometry messages to process")
    enc_order = np.argsort(np.asarray(enc_t), kind="stable")
    return RawLogData(
        path=path,
        zero_angle_rad=float(zero_angle_rad),
        T_base_mount=T_base_mount,
        ro=_series(ro_t, ro_T),
        ground_truth=_series(gt_t, gt_T),
        encoder_stamps_ns=np.asarray(enc_t, dtype=np.int64)[enc_order],
        encoder_raw_rad=np.asarray(enc_p)[enc_order],
        scans=sorted(scans, key=lambda s: s.stamp_ns),
        damage=damage,
    )


def write_tum(path: Path, series: PoseSeries) -> None:
    """Write a pose series as a ``.tum`` file (DESIGN §2)."""
    try:
        path.write_text(format_tum(series.stamps_ns, series.T))
    except OSError as exc:
        raise OfflineError(f"cannot write {path}: {exc.strerror}") from None
