"""The pose-tagged inspection log export: one writer and one reader per format, and the zip.

Formats: ``poses.csv`` (:mod:`.poses_csv`), nerfstudio ``transforms.json`` (:mod:`.nerfstudio`),
COLMAP ``cameras.txt`` + ``images.txt`` (:mod:`.colmap`), XMP sidecars (:mod:`.xmp`), README
(:mod:`.readme`); :func:`stream_zip` streams them with the images.
"""

from __future__ import annotations

from server.inspection.colmap import ColmapImage, read_colmap, write_colmap
from server.inspection.nerfstudio import NerfFrame, read_transforms, write_transforms
from server.inspection.poses_csv import PoseRow, read_poses_csv, write_poses_csv
from server.inspection.records import ExportImage, InspectionError
from server.inspection.xmp import XmpPose, read_xmp, sidecar_name, write_xmp
from server.inspection.zipper import ZipEntry, inspection_files, stream_zip

__all__ = [
    "ColmapImage",
    "ExportImage",
    "InspectionError",
    "NerfFrame",
    "PoseRow",
    "XmpPose",
    "ZipEntry",
    "inspection_files",
    "read_colmap",
    "read_poses_csv",
    "read_transforms",
    "read_xmp",
    "sidecar_name",
    "stream_zip",
    "write_colmap",
    "write_poses_csv",
    "write_transforms",
    "write_xmp",
]
