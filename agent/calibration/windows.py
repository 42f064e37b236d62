"""Displacements over consecutive windows, FC against LiDAR, from pose series (no odometry here).

Each window's displacement is that of the laser's origin, in the LiDAR's body frame at the
window's start. The FC's displacement keeps only what the FC measures well: its *horizontal*
motion, turned from the FC's heading to the LiDAR's by their offset averaged over the window
(the FC's heading drifts, and a drift within a window turns what it integrated by half of it,
which would read as zero angle), completed with the LiDAR's height change, and brought into the
same body frame with the LiDAR's attitude — so neither the FC's barometer nor its roll/pitch
error, both large next to the millimetres looked for when the drone tilts 20° to brake, enters
the comparison. Without a LiDAR trajectory (a prediction) the FC's own poses stand in for both.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agent.calibration.hand_eye import Windows
from agent.odometry.pose_track import PoseTrack
from agent.offline.log_data import PoseSeries
from shared.timeutil import NS_PER_S

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

WINDOW_S = 1.0
"""Window length where no sweep knots are given: one sweep (a half turn of the servo), the
interval at which the LiDAR odometry corrects the FC's pose."""
GAIN_SAMPLES_PER_WINDOW = 10
"""Attitude samples per window for the bias gain ∫ R(t₀)ᵀ P R(t) dt: at the 40°/s yaw-rate
limit of the scenarios the midpoint rule errs by < 0.1 %."""
MIN_WINDOW_MOTION_M = 0.2
"""A window counts as moving when the drone went at least this far horizontally."""
MIN_MOVING_WINDOWS = 10
"""Fewer moving windows than this tell nothing about the zero angle (the motion method refuses)."""
LAG_STEP_NS = 10_000_000
"""Time shift (10 ms, one FC sample) of the finite difference ∂d_fc/∂(FC clock offset)."""
_HORIZONTAL = np.diag([1.0, 1.0, 0.0])


def track(series: PoseSeries) -> PoseTrack:
    """``series`` as an interpolating :class:`PoseTrack`."""
    out = PoseTrack()
    out.append(series.stamps_ns, series.T)
    return out


def window_edges(start_ns: int, end_ns: int) -> IntArray:
    """Window boundaries WINDOW_S apart from ``start_ns``, the last at or before ``end_ns``."""
    step = round(WINDOW_S * NS_PER_S)
    return np.arange(start_ns, end_ns + 1, step, dtype=np.int64)


def _yaw(R: FloatArray) -> FloatArray:
    return np.asarray(np.arctan2(R[..., 1, 0], R[..., 0, 0]))


def _wrap(angle_rad: FloatArray) -> FloatArray:
    return np.asarray(np.remainder(angle_rad + np.pi, 2.0 * np.pi) - np.pi)


def _points(T: FloatArray, origin_base: FloatArray) -> FloatArray:
    return np.asarray(T[:, :3, 3] + T[:, :3, :3] @ origin_base)


def fc_displacements(T_fc: FloatArray, T_lidar: FloatArray, origin_base: FloatArray) -> FloatArray:
    """The FC's displacement over each window (N, 2), as described in the module docstring:
    ``T_fc`` (N + 1, 4, 4) at the edges, ``T_lidar`` the LiDAR's poses there."""
    p_fc, p_lidar = _points(T_fc, origin_base), _points(T_lidar, origin_base)
    offset = _wrap(_yaw(T_lidar[:, :3, :3]) - _yaw(T_fc[:, :3, :3]))
    turn = offset[:-1] + 0.5 * _wrap(np.diff(offset))  # the window's mean heading offset
    c, s = np.cos(turn), np.sin(turn)
    dp = np.diff(p_fc, axis=0)
    world = np.stack(
        [c * dp[:, 0] - s * dp[:, 1], s * dp[:, 0] + c * dp[:, 1], np.diff(p_lidar[:, 2])], axis=1
    )
    return np.asarray(np.einsum("nji,nj->ni", T_lidar[:-1, :3, :3], world)[:, :2])


def lidar_displacements(T_lidar: FloatArray, origin_base: FloatArray) -> FloatArray:
    """The LiDAR's displacement over each window (N, 2) in its body frame at the window's start."""
    dp = np.diff(_points(T_lidar, origin_base), axis=0)
    return np.asarray(np.einsum("nji,nj->ni", T_lidar[:-1, :3, :3], dp)[:, :2])


def bias_gains(fc: PoseTrack, edges_ns: IntArray) -> FloatArray:
    """G_k = ∫ [R(t_k)ᵀ P R(t)] dt over each window (N, 2, 3) s, P the projection on the
    horizontal: how a constant 3-axis body-frame velocity bias adds up into window k's
    body-frame horizontal displacement while the body turns and tilts (the FC's height comes
    from its barometer, so only the bias's horizontal part moves its position)."""
    n = edges_ns.size - 1
    frac = (np.arange(GAIN_SAMPLES_PER_WINDOW) + 0.5) / GAIN_SAMPLES_PER_WINDOW
    width_ns = np.diff(edges_ns).astype(np.float64)
    t = edges_ns[:-1, None] + np.round(frac[None, :] * width_ns[:, None]).astype(np.int64)
    R = fc.at(t.reshape(-1))[:, :3, :3].reshape(n, GAIN_SAMPLES_PER_WINDOW, 3, 3)
    R0 = fc.at(edges_ns[:-1])[:, :3, :3]
    rel = np.einsum("nji,jk,nskl->nsil", R0, _HORIZONTAL, R)[:, :, :2, :]
    return np.asarray(rel.mean(axis=1) * (width_ns / NS_PER_S)[:, None, None])


def pose_windows(
    fc: PoseSeries, origin_base: FloatArray, edges_ns: IntArray, lidar_T: FloatArray | None = None
) -> Windows:
    """:class:`Windows` between ``edges_ns`` for the point ``origin_base`` (the laser's origin):
    the FC's poses ``fc``, the LiDAR's ``lidar_T`` (N + 1, 4, 4) at the edges (the FC's own
    when None: what a prediction without odometry uses)."""
    fc_track = track(fc)
    T_fc = fc_track.at(edges_ns)
    T_lidar = T_fc if lidar_T is None else np.asarray(lidar_T)
    d_fc = fc_displacements(T_fc, T_lidar, origin_base)
    late = fc_displacements(fc_track.at(edges_ns - LAG_STEP_NS), T_lidar, origin_base)
    early = fc_displacements(fc_track.at(edges_ns + LAG_STEP_NS), T_lidar, origin_base)
    return Windows(
        d_fc=d_fc,
        d_lidar=lidar_displacements(T_lidar, origin_base),
        t_s=((edges_ns[:-1] + edges_ns[1:]) / 2.0 - edges_ns[0]) / NS_PER_S,
        width_s=np.diff(edges_ns) / NS_PER_S,
        bias_gain_s=bias_gains(fc_track, edges_ns),
        lag_gain_m_s=(late - early) / (2.0 * LAG_STEP_NS / NS_PER_S),
        edge_heading_rad=_yaw(T_lidar[:, :3, :3]),
    )
