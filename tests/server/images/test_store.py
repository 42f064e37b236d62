"""The image store on disk: names, duplicates, records that survive a restart."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.images.errors import ImagesError
from server.images.store import ImageRecord, ImageStore, safe_name
from shared import camera, se3, tagging
from tests.server.images.conftest import jpeg_bytes

T_NS = 1_765_000_000_000_000_000


def _record(name: str = "a.jpg") -> ImageRecord:
    tag = tagging.ImageTag(T_NS, tagging.INTERPOLATED, se3.identity(), gap_s=0.02)
    return ImageRecord(name, "f1", "d1", "live", "", 0, 640, 480, T_NS, tag,
                       sequence=4, intrinsics=camera.PinholeIntrinsics.from_hfov())  # fmt: skip


def test_records_survive_a_new_store_and_duplicates_are_found(tmp_path: Path) -> None:
    store = ImageStore(tmp_path)
    data = jpeg_bytes(T_NS)
    stored, created = store.add(_record(), data)
    assert created and stored.size_bytes == len(data) and len(stored.sha256) == 64
    assert store.image_path("f1", "a.jpg").read_bytes() == data
    assert store.thumbnail_path("f1", "a.jpg").stat().st_size > 0
    reopened = ImageStore(tmp_path)
    (again,) = reopened.records("f1")
    assert again.to_dict() == stored.to_dict()
    duplicate, created = reopened.add(_record("b.jpg"), data)
    assert not created and duplicate.name == "a.jpg"
    other, created = reopened.add(_record(), jpeg_bytes(T_NS, colour=(1, 2, 3)))
    assert created and other.name == "a-1.jpg"
    assert [r.name for r in reopened.records("f1")] == ["a-1.jpg", "a.jpg"]


def test_names_and_ids_that_are_not_plain_are_refused(tmp_path: Path) -> None:
    store = ImageStore(tmp_path)
    for bad in ("../x.jpg", "x.png", ".hidden.jpg", "a/b.jpg"):
        with pytest.raises(ImagesError):
            store.image_path("f1", bad)
    with pytest.raises(ImagesError):
        store.folder("../etc")
    assert store.records("never-seen") == []


def test_safe_name_from_uploaded_file_names() -> None:
    assert safe_name("IMG_0001.JPG", "u") == "IMG_0001.jpg"
    assert safe_name("C:\\DCIM\\100\\IMG 7.jpeg", "u") == "IMG_7.jpeg"
    assert safe_name("../../etc/passwd", "u") == "passwd.jpg"
    assert safe_name(None, "upload") == "upload.jpg"
    assert safe_name("....jpg", "u") == "u.jpg"
