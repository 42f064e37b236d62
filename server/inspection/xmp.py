"""XMP sidecars (``<image stem>.xmp`` beside each image) with the pose in our own namespace.

Namespace ``tam`` = :data:`TAM_NS`. Properties (``rdf:Description`` attributes): ``tam:Time``
(exposure, epoch s with 9 decimals, empty if unknown), ``tam:Frame`` (``odom``),
``tam:Quality`` and, when tagged, ``tam:Position`` ("x y z", m) and ``tam:Orientation``
("qw qx qy qz") of the camera-to-``odom`` pose of the OpenCV optical frame (x right, y down,
z forward), plus ``tam:Reason`` when untagged.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.etree import ElementTree as ET

import numpy as np
import numpy.typing as npt

from server.inspection.poses_csv import _parse_time, _time_text
from server.inspection.records import ExportImage, InspectionError
from shared import se3
from shared.tagging import FRAME

TAM_NS = "https://tam.example/ns/1.0/"
RDF_NS = "http://www.w3.org/1999/02/22-rdf-syntax-ns#"
X_NS = "adobe:ns:meta/"


@dataclass(frozen=True, slots=True)
class XmpPose:
    stamp_ns: int | None
    T_frame_camera: npt.NDArray[np.float64] | None
    frame: str
    quality: str
    reason: str | None


def sidecar_name(image_name: str) -> str:
    """``IMG_0001.jpg`` → ``IMG_0001.xmp``."""
    stem, dot, _ = image_name.rpartition(".")
    return f"{stem if dot else image_name}.xmp"


def write_xmp(image: ExportImage) -> str:
    """The sidecar's XML text."""
    ET.register_namespace("x", X_NS)
    ET.register_namespace("rdf", RDF_NS)
    ET.register_namespace("tam", TAM_NS)
    root = ET.Element(f"{{{X_NS}}}xmpmeta")
    rdf = ET.SubElement(root, f"{{{RDF_NS}}}RDF")
    attrs = {
        f"{{{RDF_NS}}}about": "",
        f"{{{TAM_NS}}}Time": _time_text(image.stamp_ns),
        f"{{{TAM_NS}}}Frame": FRAME,
        f"{{{TAM_NS}}}Quality": image.tag.quality,
    }
    T = image.tag.T_odom_camera
    if T is not None:
        t, (qx, qy, qz, qw) = se3.to_translation_quaternion(T)
        attrs[f"{{{TAM_NS}}}Position"] = " ".join(f"{v:.6f}" for v in t)
        attrs[f"{{{TAM_NS}}}Orientation"] = " ".join(f"{v:.9f}" for v in (qw, qx, qy, qz))
    if image.tag.reason:
        attrs[f"{{{TAM_NS}}}Reason"] = image.tag.reason
    ET.SubElement(rdf, f"{{{RDF_NS}}}Description", attrs)
    body = ET.tostring(root, encoding="unicode")
    return (
        f'<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n{body}\n<?xpacket end="w"?>\n'
    )


def read_xmp(text: str) -> XmpPose:
    """The pose of a sidecar written by :func:`write_xmp`."""
    try:
        start, end = text.index("<x:xmpmeta"), text.rindex("</x:xmpmeta>")
        root = ET.fromstring(text[start : end + len("</x:xmpmeta>")])
        desc = root.find(f"{{{RDF_NS}}}RDF/{{{RDF_NS}}}Description")
        if desc is None:
            raise InspectionError("XMP without rdf:Description")

        def get(key: str) -> str | None:
            return desc.get(f"{{{TAM_NS}}}{key}")

        T = None
        position, orientation = get("Position"), get("Orientation")
        if position is not None and orientation is not None:
            qw, qx, qy, qz = (float(v) for v in orientation.split())
            T = se3.from_translation_quaternion([float(v) for v in position.split()],
                                                [qx, qy, qz, qw])  # fmt: skip
        return XmpPose(
            _parse_time(get("Time") or ""),
            T,
            get("Frame") or "",
            get("Quality") or "",
            get("Reason"),
        )
    except (ValueError, ET.ParseError) as exc:
        if isinstance(exc, InspectionError):
            raise
        raise InspectionError(f"malformed XMP: {exc}") from None
