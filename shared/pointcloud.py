"""``sensor_msgs/PointCloud2`` of float32 x, y, z ↔ ``(N, 3)`` arrays (``/tam/sweep``)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared import msgs
from shared.conversions import FRAME_ODOM, header
from shared.errors import TamError

XYZ_FIELDS = ("x", "y", "z")
FLOAT32_BYTES = 4
POINT_STEP_BYTES = 3 * FLOAT32_BYTES


class PointCloudFormatError(TamError, ValueError):
    """A PointCloud2 whose layout is not float32 x, y, z in a buffer of the stated size."""


def xyz_pointcloud2(
    stamp_ns: int, points: npt.ArrayLike, frame_id: str = FRAME_ODOM
) -> msgs.PointCloud2:
    """An unordered cloud (height 1) of ``(N, 3)`` points, fields x, y, z float32."""
    xyz = np.ascontiguousarray(np.asarray(points).reshape(-1, 3), dtype="<f4")
    n = int(xyz.shape[0])
    return msgs.PointCloud2(
        header=header(stamp_ns, frame_id),
        height=1,
        width=n,
        fields=[
            msgs.PointField(
                name=name, offset=FLOAT32_BYTES * i, datatype=msgs.PointField.FLOAT32, count=1
            )
            for i, name in enumerate(XYZ_FIELDS)
        ],
        is_bigendian=False,
        point_step=POINT_STEP_BYTES,
        row_step=POINT_STEP_BYTES * n,
        data=xyz.tobytes(),
        is_dense=True,
    )


def pointcloud2_xyz(cloud: msgs.PointCloud2) -> npt.NDArray[np.float32]:
    """The finite points of ``cloud`` (float32 x, y, z fields, any point step, either byte
    order) as an ``(N, 3)`` float32 array; :class:`PointCloudFormatError` if the layout lies."""
    fields = {f.name: f for f in cloud.fields}
    for name in XYZ_FIELDS:
        f = fields.get(name)
        if f is None or f.datatype != msgs.PointField.FLOAT32 or f.count not in (0, 1):
            raise PointCloudFormatError(f"PointCloud2 field {name!r} missing or not one float32")
        if f.offset + FLOAT32_BYTES > cloud.point_step:
            raise PointCloudFormatError(f"PointCloud2 field {name!r} beyond point_step")
    n_points = int(cloud.width) * int(cloud.height)
    if n_points == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if cloud.row_step < cloud.width * cloud.point_step:
        raise PointCloudFormatError("PointCloud2 row_step shorter than width * point_step")
    if len(cloud.data) < cloud.row_step * cloud.height:
        raise PointCloudFormatError("PointCloud2 data shorter than row_step * height")
    endian = ">" if cloud.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": list(XYZ_FIELDS),
            "formats": [endian + "f4"] * 3,
            "offsets": [fields[n].offset for n in XYZ_FIELDS],
            "itemsize": cloud.point_step,
        }
    )
    rows = np.frombuffer(cloud.data, dtype=np.uint8, count=cloud.row_step * cloud.height)
    rows = rows.reshape(cloud.height, cloud.row_step)[:, : cloud.width * cloud.point_step]
    points = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    xyz = np.stack([points[n] for n in XYZ_FIELDS], axis=1).astype(np.float32)
    return xyz[np.isfinite(xyz).all(axis=1)]
