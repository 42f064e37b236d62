"""``sensor_msgs/PointCloud2`` with float32 ``x``, ``y``, ``z`` fields → an (N, 3) float32 array."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from server.errors import ServerError
from shared import msgs

XYZ_FIELDS = ("x", "y", "z")
FLOAT32_BYTES = 4


class CloudFormatError(ServerError, ValueError):
    """A PointCloud2 whose layout is not float32 x, y, z in a buffer of the stated size."""


def xyz_from_pointcloud2(cloud: msgs.PointCloud2) -> npt.NDArray[np.float32]:
    """The finite points of ``cloud`` as an (N, 3) float32 array (one vectorised view)."""
    fields = {f.name: f for f in cloud.fields}
    for name in XYZ_FIELDS:
        f = fields.get(name)
        if f is None or f.datatype != msgs.PointField.FLOAT32 or f.count not in (0, 1):
            raise CloudFormatError(f"PointCloud2 field {name!r} missing or not one float32")
        if f.offset + FLOAT32_BYTES > cloud.point_step:
            raise CloudFormatError(f"PointCloud2 field {name!r} beyond point_step")
    n_points = int(cloud.width) * int(cloud.height)
    if n_points == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if cloud.row_step < cloud.width * cloud.point_step:
        raise CloudFormatError("PointCloud2 row_step shorter than width * point_step")
    if len(cloud.data) < cloud.row_step * cloud.height:
        raise CloudFormatError("PointCloud2 data shorter than row_step * height")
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
