"""``/tam/sweep`` clouds: voxel downsampling to the bandwidth budget; PointCloud2 of float32
x, y, z."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agent.odometry.voxel import voxel_centroids
from shared import conversions as conv
from shared import msgs

FloatArray = npt.NDArray[np.float64]

SWEEP_VOXEL_M = 0.3
"""Voxel side of the streamed sweep (one centroid per voxel)."""
MAX_SWEEP_POINTS = 12_000
"""12 000 points × 12 B = 144 kB per 1 Hz sweep: the sweep's share of the 250 kB/s budget."""
POINT_STEP_BYTES = 12
_XYZ_FIELDS = ("x", "y", "z")


def downsample_sweep(
    points_odom: FloatArray, voxel_m: float = SWEEP_VOXEL_M, max_points: int = MAX_SWEEP_POINTS
) -> FloatArray:
    """Voxel centroids, then an even stride if still above ``max_points``."""
    pts = voxel_centroids(np.asarray(points_odom, dtype=np.float64).reshape(-1, 3), voxel_m)
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(np.int64)]
    return pts


def pointcloud2_msg(stamp_ns: int, points_odom: FloatArray) -> msgs.PointCloud2:
    """An unordered cloud (height 1) of ``(N, 3)`` points, fields x, y, z float32, frame odom."""
    xyz = np.ascontiguousarray(np.asarray(points_odom).reshape(-1, 3), dtype="<f4")
    n = int(xyz.shape[0])
    return msgs.PointCloud2(
        header=conv.header(stamp_ns, conv.FRAME_ODOM),
        height=1,
        width=n,
        fields=[
            msgs.PointField(name=name, offset=4 * i, datatype=msgs.PointField.FLOAT32, count=1)
            for i, name in enumerate(_XYZ_FIELDS)
        ],
        is_bigendian=False,
        point_step=POINT_STEP_BYTES,
        row_step=POINT_STEP_BYTES * n,
        data=xyz.tobytes(),
        is_dense=True,
    )


def pointcloud2_xyz(msg: msgs.PointCloud2) -> npt.NDArray[np.float32]:
    """``(N, 3)`` float32 points of a cloud with float32 x, y, z fields (any point step)."""
    offsets = {f.name: f.offset for f in msg.fields if f.datatype == msgs.PointField.FLOAT32}
    if not all(name in offsets for name in _XYZ_FIELDS):
        raise ValueError("PointCloud2 without float32 x, y, z fields")
    n = msg.width * msg.height
    if msg.point_step < POINT_STEP_BYTES or len(msg.data) < n * msg.point_step:
        raise ValueError(f"PointCloud2 data too short for {n} points")
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": list(_XYZ_FIELDS),
            "formats": [order + "f4"] * 3,
            "offsets": [offsets[name] for name in _XYZ_FIELDS],
            "itemsize": msg.point_step,
        }
    )
    rec = np.frombuffer(msg.data, dtype=dtype, count=n)
    return np.stack([rec[name] for name in _XYZ_FIELDS], axis=1).astype(np.float32)
