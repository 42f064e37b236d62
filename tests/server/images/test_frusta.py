"""Frusta in a real viser scene (loopback): one per tagged image, at its pose, image attached."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser

from server.images.frusta import FRUSTUM_COLOUR, SELECTED_COLOUR, ImageFrusta
from server.images.store import ImageRecord, ImageStore
from shared import camera, se3, tagging
from tests.server.conftest import free_port
from tests.server.images.conftest import jpeg_bytes

T_NS = 1_765_000_000_000_000_000


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield s
    finally:
        s.stop()


def _stored(
    store: ImageStore, name: str, T: np.ndarray | None, flight: str = "f1", drone: str = "d1"
) -> ImageRecord:
    tag = (
        tagging.untagged(T_NS, tagging.REASON_NO_POSE)
        if T is None
        else tagging.ImageTag(T_NS, tagging.INTERPOLATED, T, gap_s=0.02)
    )
    record = ImageRecord(name, flight, drone, "live", "", 0, 640, 480, T_NS, tag,
                         intrinsics=camera.PinholeIntrinsics.from_hfov())  # fmt: skip
    colour = (len(name) * 30 % 255, 100, 100)
    stored, _ = store.add(record, jpeg_bytes(T_NS, colour=colour))
    return stored


def test_one_frustum_per_tagged_image_at_its_pose(
    server: viser.ViserServer, tmp_path: Path
) -> None:
    store = ImageStore(tmp_path)
    T = se3.from_rotvec_translation([0.1, -0.2, 0.7], [1.0, 2.0, 3.0])
    records = [
        _stored(store, "a.jpg", T),
        _stored(store, "bb.jpg", se3.identity()),
        _stored(store, "ccc.jpg", None),
    ]
    selected: list[str] = []
    frusta = ImageFrusta(
        server.scene,
        lambda r: store.thumbnail_path(r.flight, r.name),
        lambda r: selected.append(r.name),
    )
    frusta.show(records)
    assert frusta.names == ["/images/f1/a_jpg", "/images/f1/bb_jpg"]
    handle = frusta._handles["/images/f1/a_jpg"]
    np.testing.assert_allclose(handle.position, T[:3, 3])
    q_xyzw = se3.quat_wxyz_to_xyzw(handle.wxyz)
    np.testing.assert_allclose(
        se3.from_translation_quaternion(handle.position, q_xyzw), T, atol=1e-6
    )
    assert handle.fov == pytest.approx(2 * np.arctan(240 / records[0].intrinsics.fy))  # type: ignore[union-attr]
    frusta.show(records[1:2])
    assert frusta.names == ["/images/f1/bb_jpg"]
    frusta.clear()
    assert frusta.names == []


def test_selection_highlights_one_frustum(server: viser.ViserServer, tmp_path: Path) -> None:
    store = ImageStore(tmp_path)
    records = [_stored(store, "a.jpg", se3.identity()), _stored(store, "bb.jpg", se3.identity())]
    frusta = ImageFrusta(server.scene, lambda r: store.thumbnail_path(r.flight, r.name))
    frusta.show(records)
    frusta.select("f1", "bb.jpg")
    colours = {k: tuple(h.color) for k, h in frusta._handles.items()}
    assert colours["/images/f1/bb_jpg"] == SELECTED_COLOUR
    assert colours["/images/f1/a_jpg"] == FRUSTUM_COLOUR
    frusta.add(records[1])  # redrawn: stays highlighted
    assert tuple(frusta._handles["/images/f1/bb_jpg"].color) == SELECTED_COLOUR
    frusta.select("f1", None)
    assert frusta.selected is None


def test_live_view_shows_each_drones_flight_in_progress(
    server: viser.ViserServer, tmp_path: Path
) -> None:
    store = ImageStore(tmp_path)
    frusta = ImageFrusta(server.scene, lambda r: store.thumbnail_path(r.flight, r.name))
    frusta.add_live(_stored(store, "a.jpg", se3.identity(), flight="f1"))
    frusta.add_live(_stored(store, "b.jpg", se3.identity(), flight="g1", drone="d2"))
    assert frusta.names == ["/images/f1/a_jpg", "/images/g1/b_jpg"]
    frusta.add_live(_stored(store, "c.jpg", se3.identity(), flight="f2"))  # d1's next flight
    assert frusta.names == ["/images/f2/c_jpg", "/images/g1/b_jpg"]
