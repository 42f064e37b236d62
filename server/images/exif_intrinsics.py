"""Pinhole intrinsics of an uploaded photo from its EXIF (pure: bytes in, intrinsics out).

As photogrammetry tools do it, the first of these that gives plausible numbers:

1. ``FocalLength`` (mm) × the sensor's pixel density, ``FocalPlaneXResolution`` /
   ``FocalPlaneYResolution`` in ``FocalPlaneResolutionUnit`` (2 inch, the default; 3 cm; 4 mm;
   5 µm): ``fx = f_mm · px_per_mm_x``, ``fy = f_mm · px_per_mm_y`` (square pixels unless the two
   resolutions differ). The density is that of the image the camera wrote
   (``ExifImageWidth`` × ``ExifImageHeight``); a photo resized since is scaled to its stored size.
2. ``FocalLengthIn35mmFilm`` (mm): ``fx = fy = f35 / 36 mm · max(width, height)``, i.e. the
   longer side of the image is taken as the 36 mm width of a 35 mm frame (some tools use the
   43.3 mm diagonal instead; for a 4:3 image that gives fx 4 % larger).

Principal point at the image centre, ``(width / 2, height / 2)`` in the pixel-corner convention
of :mod:`shared.camera` (as :meth:`PinholeIntrinsics.from_hfov`), zero skew, no distortion.
Nothing is guessed: a missing, zero, non-finite or absurd focal length (fx or fy outside
[0.1, 20] × width), or stored dimensions that are not a uniform scaling of the EXIF ones
(cropped or rotated: the principal point is unknown), gives None.
"""

from __future__ import annotations

import io
import math
import numbers
from collections.abc import Mapping

from PIL import Image, UnidentifiedImageError

from shared.camera import PinholeIntrinsics

EXIF_IFD = 0x8769
TAG_FOCAL_LENGTH_MM = 0x920A
TAG_FOCAL_PLANE_X_RES = 0xA20E
TAG_FOCAL_PLANE_Y_RES = 0xA20F
TAG_FOCAL_PLANE_UNIT = 0xA210
TAG_EXIF_IMAGE_WIDTH = 0xA002
TAG_EXIF_IMAGE_HEIGHT = 0xA003
TAG_FOCAL_LENGTH_35MM = 0xA405

MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}
"""``FocalPlaneResolutionUnit`` → millimetres (2 inch, 3 cm, 4 mm, 5 µm)."""
DEFAULT_UNIT = 2
FILM_35MM_WIDTH_MM = 36.0
MIN_FX_PER_WIDTH = 0.1
MAX_FX_PER_WIDTH = 20.0
"""Plausible fx / width: 0.1 is a ~170° field of view, 20 a ~3° one."""
MAX_ASPECT_MISMATCH = 0.01
"""Stored vs EXIF dimensions scaled by more than 1 % differently in x and y: not a resize."""

Tags = Mapping[int, object]


def _positive(value: object) -> float | None:
    """A finite, positive number from an EXIF value (int, float, rational, 1-tuple)."""
    if isinstance(value, tuple) and len(value) == 1:
        value = value[0]
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    number = float(value)  # a rational over zero is NaN
    return number if math.isfinite(number) and number > 0.0 else None


def _scale_to_stored(tags: Tags, width_px: int, height_px: int) -> tuple[float, float] | None:
    """``(sx, sy)``: stored pixels per EXIF pixel; None if not a uniform scaling."""
    exif_w = _positive(tags.get(TAG_EXIF_IMAGE_WIDTH))
    exif_h = _positive(tags.get(TAG_EXIF_IMAGE_HEIGHT))
    sx = width_px / exif_w if exif_w else None
    sy = height_px / exif_h if exif_h else None
    sx = sx or sy or 1.0  # one dimension given: the scaling is taken as uniform
    sy = sy or sx
    if abs(sx / sy - 1.0) > MAX_ASPECT_MISMATCH:
        return None
    return sx, sy


def _from_focal_plane(tags: Tags, scale: tuple[float, float]) -> tuple[float, float] | None:
    """``(fx, fy)`` px from ``FocalLength`` and the focal-plane resolution, or None."""
    f_mm = _positive(tags.get(TAG_FOCAL_LENGTH_MM))
    x_res = _positive(tags.get(TAG_FOCAL_PLANE_X_RES))
    if f_mm is None or x_res is None:
        return None
    y_res = _positive(tags.get(TAG_FOCAL_PLANE_Y_RES)) or x_res
    unit = tags.get(TAG_FOCAL_PLANE_UNIT, DEFAULT_UNIT)
    mm_per_unit = MM_PER_UNIT.get(unit) if isinstance(unit, int) else None
    if mm_per_unit is None:
        return None
    return f_mm * x_res / mm_per_unit * scale[0], f_mm * y_res / mm_per_unit * scale[1]


def _from_35mm(tags: Tags, width_px: int, height_px: int) -> tuple[float, float] | None:
    """``(fx, fy)`` px from ``FocalLengthIn35mmFilm`` (36 mm = the longer side), or None."""
    f35_mm = _positive(tags.get(TAG_FOCAL_LENGTH_35MM))
    if f35_mm is None:
        return None
    f_px = f35_mm / FILM_35MM_WIDTH_MM * max(width_px, height_px)
    return f_px, f_px


def _plausible(f_px: tuple[float, float] | None, width_px: int) -> bool:
    return f_px is not None and all(
        MIN_FX_PER_WIDTH * width_px <= f <= MAX_FX_PER_WIDTH * width_px for f in f_px
    )


def intrinsics_from_tags(tags: Tags, width_px: int, height_px: int) -> PinholeIntrinsics | None:
    """Intrinsics of a ``width_px`` × ``height_px`` image from its Exif IFD tags (see the module
    docstring); None when they give no usable focal length."""
    if width_px <= 0 or height_px <= 0:
        return None
    scale = _scale_to_stored(tags, width_px, height_px)
    if scale is None:
        return None
    for f_px in (
        _from_focal_plane(tags, scale),
        _from_35mm(tags, width_px, height_px),
    ):
        if f_px is not None and _plausible(f_px, width_px):
            fx, fy = f_px
            return PinholeIntrinsics(width_px, height_px, fx, fy, width_px / 2.0, height_px / 2.0)
    return None


def read_intrinsics(jpeg: bytes) -> PinholeIntrinsics | None:
    """Intrinsics of an image (any Pillow-readable bytes) from its EXIF; None without a usable
    focal length or for unreadable bytes (never an exception)."""
    try:
        with Image.open(io.BytesIO(jpeg)) as image:
            width_px, height_px = image.size
            exif = image.getexif()
            tags: dict[int, object] = dict(exif)  # IFD0 (some writers put FocalLength there)
            tags.update(exif.get_ifd(EXIF_IFD))
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None
    return intrinsics_from_tags(tags, width_px, height_px)
