"""Checking incoming images and making thumbnails (Pillow)."""

from __future__ import annotations

import io
import warnings

from PIL import Image, UnidentifiedImageError

from server.images.errors import HTTP_UNPROCESSABLE, HTTP_UNSUPPORTED_MEDIA_TYPE, ImageRejected

THUMBNAIL_MAX_PX = 256
THUMBNAIL_QUALITY = 80
MAX_PIXELS = 200_000_000
"""Larger images are refused (decompression bombs)."""


def check_jpeg(data: bytes) -> tuple[int, int]:
    """``(width, height)`` of a complete, decodable JPEG; :class:`ImageRejected` 415 for
    anything that is not a JPEG, 422 for a corrupt or truncated one."""
    if not data:
        raise ImageRejected(HTTP_UNPROCESSABLE, "empty file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as image:
                kind = image.format
                size = image.size
                if kind != "JPEG":
                    raise ImageRejected(
                        HTTP_UNSUPPORTED_MEDIA_TYPE, f"not a JPEG image ({kind or 'unknown'})"
                    )
                if size[0] * size[1] > MAX_PIXELS:
                    raise ImageRejected(HTTP_UNPROCESSABLE, f"image too large: {size[0]}×{size[1]}")
                image.load()  # decodes every scan: a truncated file raises here
    except UnidentifiedImageError:
        raise ImageRejected(HTTP_UNSUPPORTED_MEDIA_TYPE, "not an image (expected a JPEG)") from None
    except (OSError, SyntaxError, ValueError, Image.DecompressionBombWarning) as exc:
        if isinstance(exc, ImageRejected):
            raise
        raise ImageRejected(HTTP_UNPROCESSABLE, f"corrupt JPEG: {exc}") from None
    return size


def thumbnail(data: bytes, max_px: int = THUMBNAIL_MAX_PX) -> bytes:
    """A JPEG thumbnail whose longer side is at most ``max_px``."""
    with Image.open(io.BytesIO(data)) as image:
        small = image.convert("RGB")
        small.thumbnail((max_px, max_px))
        out = io.BytesIO()
        small.save(out, "JPEG", quality=THUMBNAIL_QUALITY)
        return out.getvalue()
