"""nerfstudio ``transforms.json`` of the tagged images that have intrinsics.

nerfstudio's convention is OpenGL's: the camera looks down its −z axis with y up (x right);
``transform_matrix`` is camera-to-world (world = ``odom``, z up), so it is our OpenCV pose
right-multiplied by ``diag(1, −1, −1, 1)``. Intrinsics in pixels, pinhole (``camera_model``
``"OPENCV"`` with zero distortion), per frame (``fl_x, fl_y, cx, cy, w, h``) and at the top level
when all frames share them. ``file_path`` is relative to the file (``images/<name>``). Extra keys
``tam_time_ns`` and ``tam_quality`` keep the exposure time and the tag's quality.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from server.inspection.records import ExportImage, InspectionError
from shared.camera import PinholeIntrinsics, opencv_to_opengl

IMAGES_DIR = "images"
_INTRINSIC_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h")


@dataclass(frozen=True, slots=True)
class NerfFrame:
    """A frame read back: ``T_odom_camera`` is converted back to the OpenCV optical frame."""

    file_path: str
    T_odom_camera: npt.NDArray[np.float64]
    intrinsics: PinholeIntrinsics
    stamp_ns: int | None
    quality: str | None


def _intrinsics_dict(k: PinholeIntrinsics) -> dict[str, Any]:
    return {"fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height}


def exportable(images: list[ExportImage]) -> list[ExportImage]:
    """Images nerfstudio and COLMAP can use: tagged, with intrinsics."""
    return [i for i in images if i.tag.T_odom_camera is not None and i.intrinsics is not None]


def write_transforms(images: list[ExportImage]) -> str:
    """The JSON text."""
    frames: list[dict[str, Any]] = []
    usable = exportable(images)
    for image in usable:
        assert image.tag.T_odom_camera is not None and image.intrinsics is not None
        T_gl = opencv_to_opengl(image.tag.T_odom_camera)
        frame: dict[str, Any] = {
            "file_path": f"{IMAGES_DIR}/{image.name}",
            "transform_matrix": T_gl.tolist(),
            **_intrinsics_dict(image.intrinsics),
            "tam_time_ns": image.stamp_ns,
            "tam_quality": image.tag.quality,
        }
        frames.append(frame)
    doc: dict[str, Any] = {"camera_model": "OPENCV"}
    shared = {i.intrinsics for i in usable}
    if len(shared) == 1:
        only = shared.pop()
        assert only is not None
        doc.update(_intrinsics_dict(only))
        doc.update({"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0})
    doc["frames"] = frames
    return json.dumps(doc, indent=2)


def read_transforms(text: str) -> list[NerfFrame]:
    """Frames of a ``transforms.json`` (per-frame intrinsics, else the top-level ones)."""
    try:
        doc = json.loads(text)
        out: list[NerfFrame] = []
        for frame in doc["frames"]:
            values = {k: frame.get(k, doc.get(k)) for k in _INTRINSIC_KEYS}
            intrinsics = PinholeIntrinsics(
                int(values["w"]),
                int(values["h"]),
                float(values["fl_x"]),
                float(values["fl_y"]),
                float(values["cx"]),
                float(values["cy"]),
            )
            T_gl = np.asarray(frame["transform_matrix"], dtype=np.float64)
            if T_gl.shape != (4, 4):
                raise InspectionError("transform_matrix must be 4×4")
            stamp = frame.get("tam_time_ns")
            out.append(
                NerfFrame(
                    str(frame["file_path"]),
                    opencv_to_opengl(T_gl),
                    intrinsics,
                    None if stamp is None else int(stamp),
                    frame.get("tam_quality"),
                )
            )
        return out
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, InspectionError):
            raise
        raise InspectionError(f"malformed transforms.json: {exc}") from None
