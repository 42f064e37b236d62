"""A drone's corrected trajectory: ``/tam/pose`` with the refined spans of ``/tam/path`` merged in.

``/tam/pose`` is streamed live (the latest sweep correction extrapolated to each RO sample);
about a sweep later the agent publishes ``/tam/path``, the final poses of the knot interval that
sweep settled (``nav_msgs/msg/Path`` in ``odom``, poses from the interval's start to its end,
header stamp = the end), and every few sweeps the run of intervals its live re-solve of the pose
graph moved (``mapping.live_smoothing_sweeps``), knot to knot. Inside each path's span
``[first pose, last pose]`` its poses replace every other sample; where paths overlap the later
one (in arrival order) wins.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from agent.rawlog import RawLogReader
from server.flights.readable import readable_messages
from shared import conversions as conv
from shared import se3
from shared.cdr_fields import path_frame_stamps_poses
from shared.topics import TOPIC_TAM_PATH

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
RefinedSpan = tuple[IntArray, FloatArray]
"""One path's ``(stamps_ns (M,) strictly increasing, T_odom_base (M, 4, 4))``."""


def path_span(payload: bytes) -> RefinedSpan:
    """The poses of a ``/tam/path`` payload; ``ValueError`` (or :class:`msgs.MessageError`) if
    it does not decode, is empty, not in ``odom``, not strictly increasing or not finite."""
    frame, stamp_list, row_list = path_frame_stamps_poses(payload)
    if not stamp_list:
        raise ValueError("a path without poses")
    if frame != conv.FRAME_ODOM:
        raise ValueError(f"a path in {frame!r}, not {conv.FRAME_ODOM!r}")
    stamps = np.array(stamp_list, dtype=np.int64)
    if np.any(np.diff(stamps) <= 0):
        raise ValueError("path stamps are not strictly increasing")
    rows = np.array(row_list, dtype=np.float64)
    norm = np.linalg.norm(rows[:, 3:], axis=1)
    if not (np.isfinite(rows).all() and np.all(norm > se3.MIN_QUATERNION_NORM)):
        raise ValueError("a path pose is not finite or has a zero quaternion")
    return stamps, se3.from_translation_quaternion(rows[:, :3], rows[:, 3:])


def recorded_spans(reader: RawLogReader) -> list[RefinedSpan]:
    """Every readable ``/tam/path`` of a log, in file (receive) order; unreadable ones skipped."""
    return readable_messages(reader, TOPIC_TAM_PATH, path_span)


def _covered(stamps: IntArray, starts: IntArray, ends: IntArray) -> npt.NDArray[np.bool_]:
    """Which ``stamps`` lie in any ``[starts[i], ends[i]]``."""
    order = np.argsort(starts, kind="stable")
    starts, reach = starts[order], np.maximum.accumulate(ends[order])
    last = np.searchsorted(starts, stamps, side="right") - 1
    return (last >= 0) & (reach[np.maximum(last, 0)] >= stamps)


def merge_refined(
    stamps_ns: IntArray, T_odom_base: FloatArray, spans: Sequence[RefinedSpan]
) -> tuple[IntArray, FloatArray]:
    """``stamps_ns`` (N,) increasing and poses (N, 4, 4) with each span's poses in place of
    every sample inside it (later spans win); strictly increasing stamps, poses alike."""
    if not spans:
        return stamps_ns, T_odom_base
    starts = np.array([s[0][0] for s in spans], dtype=np.int64)
    ends = np.array([s[0][-1] for s in spans], dtype=np.int64)
    keep = ~_covered(stamps_ns, starts, ends)
    parts_t, parts_T = [stamps_ns[keep]], [T_odom_base[keep]]
    for i, (t, T) in enumerate(spans):
        later = (starts <= t[-1]) & (ends >= t[0])
        later[: i + 1] = False
        mine = ~_covered(t, starts[later], ends[later]) if later.any() else np.ones(t.size, bool)
        parts_t.append(t[mine])
        parts_T.append(T[mine])
    t_all, T_all = np.concatenate(parts_t), np.concatenate(parts_T)
    order = np.argsort(t_all, kind="stable")
    t_all, T_all = t_all[order], T_all[order]
    last_of_run = np.append(np.diff(t_all) > 0, True)
    return t_all[last_of_run], T_all[last_of_run]
