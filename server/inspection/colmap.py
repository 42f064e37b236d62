"""COLMAP text model: ``cameras.txt`` and ``images.txt`` of the tagged images with intrinsics.

``cameras.txt``: ``CAMERA_ID PINHOLE WIDTH HEIGHT fx fy cx cy`` (one camera per distinct
intrinsics). ``images.txt``: per image two lines, ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME``
and an empty POINTS2D line. The pose is **world-to-camera** (``x_cam = R·x_odom + t``) of the
OpenCV optical frame, COLMAP's own convention; the camera centre is ``−Rᵀt``. No ``points3D.txt``
(an empty one is written so COLMAP loads the model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.inspection.nerfstudio import exportable
from server.inspection.records import ExportImage, InspectionError
from shared import se3
from shared.camera import PinholeIntrinsics

CAMERA_MODEL = "PINHOLE"


@dataclass(frozen=True, slots=True)
class ColmapImage:
    """An image read back: ``T_camera_odom`` (world-to-camera) and its camera's intrinsics."""

    image_id: int
    name: str
    T_camera_odom: npt.NDArray[np.float64]
    intrinsics: PinholeIntrinsics


def write_colmap(images: list[ExportImage]) -> tuple[str, str]:
    """``(cameras.txt, images.txt)`` texts."""
    usable = exportable(images)
    camera_ids: dict[PinholeIntrinsics, int] = {}
    for image in usable:
        assert image.intrinsics is not None
        camera_ids.setdefault(image.intrinsics, len(camera_ids) + 1)
    cameras = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[fx, fy, cx, cy]",
        f"# Number of cameras: {len(camera_ids)}",
    ]
    for k, cam_id in camera_ids.items():
        params = " ".join(repr(float(v)) for v in (k.fx, k.fy, k.cx, k.cy))
        cameras.append(f"{cam_id} {CAMERA_MODEL} {k.width} {k.height} {params}")
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(usable)}",
    ]
    for image_id, image in enumerate(usable, start=1):
        assert image.tag.T_odom_camera is not None and image.intrinsics is not None
        t, q_xyzw = se3.to_translation_quaternion(se3.invert(image.tag.T_odom_camera))
        qx, qy, qz, qw = q_xyzw
        values = " ".join(repr(float(v)) for v in (qw, qx, qy, qz, *t))
        lines.append(f"{image_id} {values} {camera_ids[image.intrinsics]} {image.name}")
        lines.append("")
    return "\n".join(cameras) + "\n", "\n".join(lines) + "\n"


def read_colmap(cameras_txt: str, images_txt: str) -> list[ColmapImage]:
    """Images of a COLMAP text model (PINHOLE / SIMPLE_PINHOLE cameras)."""
    cameras: dict[int, PinholeIntrinsics] = {}
    try:
        for line in cameras_txt.splitlines():
            if not line.strip() or line.startswith("#"):
                continue
            fields = line.split()
            cam_id, model, w, h = int(fields[0]), fields[1], int(fields[2]), int(fields[3])
            params = [float(v) for v in fields[4:]]
            if model == "SIMPLE_PINHOLE":
                params = [params[0], params[0], params[1], params[2]]
            elif model != CAMERA_MODEL:
                raise InspectionError(f"unsupported COLMAP camera model {model}")
            cameras[cam_id] = PinholeIntrinsics(w, h, *params)
        out: list[ColmapImage] = []
        data = [ln for ln in images_txt.split("\n") if not ln.startswith("#")]
        for header in data[0::2]:
            if not header.strip():
                continue
            fields = header.split(maxsplit=9)
            qw, qx, qy, qz, tx, ty, tz = (float(v) for v in fields[1:8])
            T = se3.from_translation_quaternion([tx, ty, tz], [qx, qy, qz, qw])
            out.append(ColmapImage(int(fields[0]), fields[9], T, cameras[int(fields[8])]))
        return out
    except (IndexError, KeyError, ValueError) as exc:
        if isinstance(exc, InspectionError):
            raise
        raise InspectionError(f"malformed COLMAP model: {exc}") from None
