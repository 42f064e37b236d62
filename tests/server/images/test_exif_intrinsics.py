"""Intrinsics of uploaded photos from EXIF: the numbers against hand-computed ones, and an
upload → export that puts a photo with a focal length into transforms.json and COLMAP."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from fractions import Fraction

import pytest
from fastapi.testclient import TestClient
from PIL import ExifTags, Image
from PIL.TiffImagePlugin import IFDRational

from agent.camera.exif import exif_bytes
from server import inspection
from server.images import exif_intrinsics as ei
from shared.camera import PinholeIntrinsics
from tests.server.images.conftest import EXPOSURE_NS

WIDTH_PX, HEIGHT_PX = 800, 600
"""Test photos: a 6.4 × 4.8 mm sensor at 800 × 600 is 125 px/mm."""
PX_PER_MM = 125
F_MM = Fraction(4)
F_PX = 500.0
"""4 mm × 125 px/mm."""


def _rational(value: float | Fraction) -> IFDRational:
    """As a camera writes it (EXIF RATIONAL)."""
    f = Fraction(value).limit_denominator(1_000_000)
    return IFDRational(f.numerator, f.denominator)


def _jpeg(
    tags: Mapping[int, object],
    size: tuple[int, int] = (WIDTH_PX, HEIGHT_PX),
    stamp_ns: int | None = None,
    colour: tuple[int, int, int] = (90, 100, 110),
) -> bytes:
    exif = Image.Exif()
    if stamp_ns is not None:
        exif.load(exif_bytes(stamp_ns))
    exif.get_ifd(ExifTags.IFD.Exif).update(tags)
    out = io.BytesIO()
    Image.new("RGB", size, colour).save(out, "JPEG", exif=exif.tobytes())
    return out.getvalue()


def _focal_plane(px_per_unit_x: float, px_per_unit_y: float, unit: int | None) -> dict[int, object]:
    tags: dict[int, object] = {
        ei.TAG_FOCAL_LENGTH_MM: _rational(F_MM),
        ei.TAG_FOCAL_PLANE_X_RES: _rational(px_per_unit_x),
        ei.TAG_FOCAL_PLANE_Y_RES: _rational(px_per_unit_y),
    }
    if unit is not None:
        tags[ei.TAG_FOCAL_PLANE_UNIT] = unit
    return tags


def _centred(fx: float, fy: float, w: int = WIDTH_PX, h: int = HEIGHT_PX) -> PinholeIntrinsics:
    return PinholeIntrinsics(w, h, fx, fy, w / 2.0, h / 2.0)


def _assert_close(actual: PinholeIntrinsics | None, expected: PinholeIntrinsics) -> None:
    assert actual is not None
    assert (actual.width, actual.height) == (expected.width, expected.height)
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(actual, name) == pytest.approx(getattr(expected, name), rel=1e-6), name


@pytest.mark.parametrize(
    ("unit", "px_per_unit"),
    [(2, PX_PER_MM * 25.4), (None, PX_PER_MM * 25.4), (3, PX_PER_MM * 10), (4, PX_PER_MM),
     (5, PX_PER_MM / 1000)],
    ids=["inch", "default-inch", "cm", "mm", "um"],
)  # fmt: skip
def test_focal_length_with_focal_plane_resolution(unit: int | None, px_per_unit: float) -> None:
    k = ei.read_intrinsics(_jpeg(_focal_plane(px_per_unit, px_per_unit, unit)))
    _assert_close(k, _centred(F_PX, F_PX))


def test_different_x_and_y_resolutions_give_non_square_pixels() -> None:
    k = ei.read_intrinsics(_jpeg(_focal_plane(125, 130, unit=4)))
    _assert_close(k, _centred(500.0, 520.0))  # 4 mm × 130 px/mm


def test_a_resized_photo_is_scaled_from_the_exif_image_size() -> None:
    tags = _focal_plane(625, 625, unit=4)  # the camera wrote 4000 × 3000 at 625 px/mm
    tags |= {ei.TAG_EXIF_IMAGE_WIDTH: 4000, ei.TAG_EXIF_IMAGE_HEIGHT: 3000}
    _assert_close(ei.read_intrinsics(_jpeg(tags)), _centred(500.0, 500.0))  # 2500 px × 800/4000
    del tags[ei.TAG_EXIF_IMAGE_HEIGHT]
    _assert_close(ei.read_intrinsics(_jpeg(tags)), _centred(500.0, 500.0))


def test_a_cropped_photo_gets_none() -> None:
    tags = _focal_plane(625, 625, unit=4)
    tags |= {ei.TAG_EXIF_IMAGE_WIDTH: 4000, ei.TAG_EXIF_IMAGE_HEIGHT: 2250}  # 16:9 → 4:3
    assert ei.read_intrinsics(_jpeg(tags)) is None


@pytest.mark.parametrize(("size", "fx"), [((800, 600), 600.0), ((600, 800), 600.0)])
def test_35mm_equivalent_takes_the_longer_side_as_36mm(size: tuple[int, int], fx: float) -> None:
    k = ei.read_intrinsics(_jpeg({ei.TAG_FOCAL_LENGTH_35MM: 27}, size=size))
    _assert_close(k, _centred(fx, fx, *size))  # 27 / 36 × 800


def test_focal_plane_is_preferred_and_35mm_is_the_fallback() -> None:
    both = _focal_plane(125, 125, unit=4) | {ei.TAG_FOCAL_LENGTH_35MM: 27}
    _assert_close(ei.read_intrinsics(_jpeg(both)), _centred(F_PX, F_PX))
    bogus_plane = _focal_plane(1, 1, unit=2) | {ei.TAG_FOCAL_LENGTH_35MM: 27}  # 0.16 px
    _assert_close(ei.read_intrinsics(_jpeg(bogus_plane)), _centred(600.0, 600.0))
    no_plane = {ei.TAG_FOCAL_LENGTH_MM: _rational(F_MM), ei.TAG_FOCAL_LENGTH_35MM: 27}
    _assert_close(ei.read_intrinsics(_jpeg(no_plane)), _centred(600.0, 600.0))


@pytest.mark.parametrize(
    "tags",
    [
        {},
        {ei.TAG_FOCAL_LENGTH_MM: _rational(F_MM)},  # no sensor size, no 35 mm equivalent
        _focal_plane(125, 125, unit=4) | {ei.TAG_FOCAL_LENGTH_MM: IFDRational(0, 1)},
        _focal_plane(125, 125, unit=4) | {ei.TAG_FOCAL_LENGTH_MM: IFDRational(4, 0)},  # NaN
        _focal_plane(125, 125, unit=1),  # "no absolute unit"
        _focal_plane(125, 125, unit=4) | {ei.TAG_FOCAL_PLANE_X_RES: IFDRational(0, 1)},
        {ei.TAG_FOCAL_LENGTH_35MM: 0},
        {ei.TAG_FOCAL_LENGTH_35MM: 1000},  # 22 222 px > 20 × 800
        {ei.TAG_FOCAL_LENGTH_35MM: 2},  # 44 px < 0.1 × 800
        _focal_plane(125 * 100, 125 * 100, unit=4),  # 50 000 px
    ],
    ids=["none", "focal-only", "zero", "nan", "unit-1", "zero-res", "35-zero", "35-long",
         "35-short", "absurd"],
)  # fmt: skip
def test_no_usable_focal_length_gives_none(tags: dict[int, object]) -> None:
    assert ei.read_intrinsics(_jpeg(tags)) is None


def test_unreadable_bytes_give_none() -> None:
    assert ei.read_intrinsics(b"not an image") is None


# -- upload → export ---------------------------------------------------------------------------


def _upload(client: TestClient, flight_id: str, data: bytes, name: str) -> dict[str, object]:
    files = {"file": (name, data, "image/jpeg")}
    response = client.post(f"/api/flights/{flight_id}/images", files=files)
    assert response.status_code == 201, response.text
    image: dict[str, object] = response.json()["image"]
    return image


def test_uploads_with_an_exif_focal_length_are_in_transforms_and_colmap(
    client: TestClient, landed: str
) -> None:
    size = (640, 480)
    wide = _jpeg({ei.TAG_FOCAL_LENGTH_35MM: 27}, size, EXPOSURE_NS, (10, 20, 30))  # fx 480
    plane = _jpeg(_focal_plane(100, 100, 4), size, EXPOSURE_NS + 10**8, (40, 50, 60))  # fx 400
    bare = _jpeg({}, size, EXPOSURE_NS + 2 * 10**8, (70, 80, 90))  # tagged, no focal length
    uploaded = {
        "wide.jpg": _upload(client, landed, wide, "wide.jpg"),
        "plane.jpg": _upload(client, landed, plane, "plane.jpg"),
        "bare.jpg": _upload(client, landed, bare, "bare.jpg"),
    }
    assert {n: i["intrinsics"] is not None for n, i in uploaded.items()} == {
        "wide.jpg": True,
        "plane.jpg": True,
        "bare.jpg": False,
    }
    listed = {i["name"]: i for i in client.get(f"/api/flights/{landed}/images").json()["images"]}
    assert listed["wide.jpg"]["intrinsics"]["fx"] == pytest.approx(480.0)
    assert listed["bare.jpg"]["intrinsics"] is None

    response = client.get(f"/api/flights/{landed}/inspection.zip")
    assert response.status_code == 200
    with zipfile.ZipFile(io.BytesIO(response.content)) as archive:
        rows = inspection.read_poses_csv(archive.read("poses.csv").decode())
        transforms = archive.read("transforms.json").decode()
        cameras_txt = archive.read("colmap/cameras.txt").decode()
        colmap = inspection.read_colmap(cameras_txt, archive.read("colmap/images.txt").decode())
        readme = archive.read("README.txt").decode()
    assert {r.name: r.quality for r in rows} == dict.fromkeys(uploaded, "interpolated")

    frames = {f.file_path: f for f in inspection.read_transforms(transforms)}
    assert set(frames) == {"images/wide.jpg", "images/plane.jpg"}
    expected = {
        "wide.jpg": _centred(480.0, 480.0, *size),
        "plane.jpg": _centred(400.0, 400.0, *size),
    }
    for name, k in expected.items():
        _assert_close(frames[f"images/{name}"].intrinsics, k)
    assert "fl_x" not in json.loads(transforms)  # two cameras: per-frame intrinsics only

    by_name = {c.name: c for c in colmap}
    assert set(by_name) == set(expected)
    for name, k in expected.items():
        _assert_close(by_name[name].intrinsics, k)
    assert len([ln for ln in cameras_txt.splitlines() if not ln.startswith("#")]) == 2
    assert "bare.jpg  no intrinsics" in readme
    assert "Images: 3 (3 tagged, 2 with" in readme
