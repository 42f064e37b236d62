"""A bounded ring of the raw messages the estimators need (live: "estimate the last N s")."""

from __future__ import annotations

import threading
from collections import deque
from pathlib import Path

import numpy as np
import numpy.typing as npt

from agent.calibration.errors import CalibrationError
from agent.lidar.sweeps import Scan
from agent.offline.log_data import PoseSeries, RawLogData
from shared import conversions as conv
from shared import msgs
from shared.timeutil import NS_PER_S
from shared.topics import (
    TOPIC_FC_ODOMETRY,
    TOPIC_IMU,
    TOPIC_JOINT_STATES,
    TOPIC_SCAN,
    TOPIC_TF_STATIC,
)

FloatArray = npt.NDArray[np.float64]
DEFAULT_KEEP_S = 180.0
"""Raw history kept: ≈ 0.5 MB/s as decoded messages (scans dominate), ≈ 100 MB: the guided
calibration manoeuvre (about 70 s) fits with room to spare."""
WANTED = (TOPIC_SCAN, TOPIC_JOINT_STATES, TOPIC_FC_ODOMETRY, TOPIC_IMU)
"""The gyro too: the odometry an estimate runs blends RO's heading with it, as offline."""


class RawRing:
    """Scans, encoder and RO of the last ``keep_s`` seconds, plus the mount; thread-safe."""

    def __init__(self, keep_s: float = DEFAULT_KEEP_S) -> None:
        self.keep_ns = round(keep_s * NS_PER_S)
        self._items: deque[tuple[int, msgs.Message]] = deque()
        self._lock = threading.Lock()
        self.T_base_mount: FloatArray | None = None

    def add(self, topic: str, msg: msgs.Message) -> None:
        """Keep ``msg`` if the estimators use its topic (the flight loop calls this)."""
        if topic == TOPIC_TF_STATIC and isinstance(msg, msgs.TFMessage):
            for tf in msg.transforms:
                if tf.child_frame_id == conv.FRAME_LASER_MOUNT:
                    self.T_base_mount = conv.transform_matrix(tf.transform)
            return
        if topic not in WANTED:
            return
        header = getattr(msg, "header", None)
        if not isinstance(header, msgs.Header):
            return
        stamp = header.stamp.to_ns()
        with self._lock:
            self._items.append((stamp, msg))
            while self._items and self._items[0][0] < stamp - self.keep_ns:
                self._items.popleft()

    def snapshot(self, seconds: float) -> list[tuple[int, msgs.Message]]:
        with self._lock:
            items = list(self._items)
        if not items:
            return []
        start = items[-1][0] - round(seconds * NS_PER_S)
        return [(t, m) for t, m in items if t >= start]

    def data(self, seconds: float, zero_angle_rad: float) -> RawLogData:
        """The last ``seconds`` as :class:`RawLogData` (θ with ``zero_angle_rad``)."""
        if self.T_base_mount is None:
            raise CalibrationError("no /tf_static mount transform received yet")
        return data_from_messages(self.snapshot(seconds), zero_angle_rad, self.T_base_mount)


def data_from_messages(
    items: list[tuple[int, msgs.Message]], zero_angle_rad: float, T_base_mount: FloatArray
) -> RawLogData:
    """Raw messages (any order) → :class:`RawLogData`, as ``load_raw_log`` builds from a file."""
    scans: list[Scan] = []
    enc: list[tuple[int, float]] = []
    ro_t: list[int] = []
    ro_T: list[FloatArray] = []
    imu_t: list[int] = []
    imu_w: list[tuple[float, float, float]] = []
    for stamp, msg in items:
        if isinstance(msg, msgs.LaserScan):
            ranges = np.asarray(msg.ranges, dtype=np.float64)
            period = msg.time_increment * NS_PER_S
            scans.append(Scan(stamp, ranges, period) if period > 0 else Scan(stamp, ranges))
        elif isinstance(msg, msgs.JointState) and msg.position.size:
            enc.append((stamp, float(msg.position[0])))
        elif isinstance(msg, msgs.Odometry):
            ro_t.append(stamp)
            ro_T.append(conv.pose_matrix(msg.pose.pose))
        elif isinstance(msg, msgs.Imu):
            w = msg.angular_velocity
            imu_t.append(stamp)
            imu_w.append((w.x, w.y, w.z))
    if len(scans) < 2 or len(enc) < 2 or len(ro_t) < 2:
        raise CalibrationError("not enough recent scans, encoder and odometry messages")
    enc.sort()
    order = np.argsort(np.asarray(ro_t), kind="stable")
    t = np.asarray(ro_t, dtype=np.int64)[order]
    T = np.stack(ro_T)[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    imu_order = np.argsort(np.asarray(imu_t, dtype=np.int64), kind="stable")
    return RawLogData(
        path=Path("<live>"),
        zero_angle_rad=float(zero_angle_rad),
        T_base_mount=T_base_mount,
        ro=PoseSeries(t[keep], T[keep]),
        ground_truth=PoseSeries(np.empty(0, dtype=np.int64), np.empty((0, 4, 4))),
        encoder_stamps_ns=np.asarray([e[0] for e in enc], dtype=np.int64),
        encoder_raw_rad=np.asarray([e[1] for e in enc]),
        scans=sorted(scans, key=lambda s: s.stamp_ns),
        imu_stamps_ns=np.asarray(imu_t, dtype=np.int64)[imu_order],
        gyro_rad_s=np.asarray(imu_w, dtype=np.float64).reshape(-1, 3)[imu_order],
    )
