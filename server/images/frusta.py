"""Camera frusta of tagged images in a viser scene, each showing its image (thumbnail).

``ImageFrusta(scene)`` keeps one frustum per image under ``/images/<flight>/<name>``: call
:meth:`ImageFrusta.show` with a flight's tagged records (replay: on seek / flight change) or
:meth:`ImageFrusta.add` as images arrive (live). viser frusta use the OpenCV camera convention,
as our tags do, so the pose goes in unchanged (quaternion converted to wxyz at this edge).
Clicking a frustum calls ``on_select(record)`` (the page can then highlight it in the gallery).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import viser
from PIL import Image

from server.images.store import ImageRecord
from shared import se3

log = logging.getLogger(__name__)

FRUSTUM_SCALE_M = 0.6
FRUSTUM_COLOUR = (240, 170, 40)
SELECTED_COLOUR = (40, 200, 255)
ROOT = "/images"


def _frustum_pose(record: ImageRecord) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    assert record.tag.T_odom_camera is not None
    t, q_xyzw = se3.to_translation_quaternion(record.tag.T_odom_camera)
    return se3.quat_xyzw_to_wxyz(q_xyzw), t


def _fov(record: ImageRecord) -> tuple[float, float]:
    """(vertical fov rad, aspect) from the intrinsics, or a 60° guess."""
    k = record.intrinsics
    aspect = record.width / record.height if record.height else 4 / 3
    if k is None:
        return math.radians(60.0) / aspect, aspect
    return 2.0 * math.atan(k.height / 2.0 / k.fy), k.width / k.height


def _load_rgb(path: Path) -> npt.NDArray[np.uint8] | None:
    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGB"))
    except OSError:
        return None


class ImageFrusta:
    """The frusta of one scene (live view or one replay session)."""

    def __init__(
        self,
        scene: viser.SceneApi,
        thumbnail_of: Callable[[ImageRecord], Path],
        on_select: Callable[[ImageRecord], None] | None = None,
    ) -> None:
        self._scene = scene
        self._thumbnail_of = thumbnail_of
        self._on_select = on_select
        self._handles: dict[str, viser.CameraFrustumHandle] = {}
        self._live_flights: dict[str, str] = {}
        """Drone → the flight whose frusta the live view shows."""
        self.selected: str | None = None
        """Scene key of the highlighted frustum."""

    @property
    def names(self) -> list[str]:
        return sorted(self._handles)

    @staticmethod
    def key(flight_id: str, name: str) -> str:
        return f"{ROOT}/{flight_id}/{name.replace('.', '_')}"

    def select(self, flight_id: str, name: str | None) -> None:
        """Highlight one image's frustum (None: none)."""
        key = None if name is None else self.key(flight_id, name)
        for k, handle in self._handles.items():
            handle.color = SELECTED_COLOUR if k == key else FRUSTUM_COLOUR
        self.selected = key if key in self._handles else None

    def add(self, record: ImageRecord) -> None:
        """Draw (or redraw) one image's frustum; untagged images have none."""
        key = self.key(record.flight, record.name)
        old = self._handles.pop(key, None)
        if old is not None:
            old.remove()
        if record.tag.T_odom_camera is None:
            return
        wxyz, position = _frustum_pose(record)
        fov, aspect = _fov(record)
        handle = self._scene.add_camera_frustum(
            key,
            fov=fov,
            aspect=aspect,
            scale=FRUSTUM_SCALE_M,
            color=SELECTED_COLOUR if key == self.selected else FRUSTUM_COLOUR,
            image=_load_rgb(self._thumbnail_of(record)),
            format="jpeg",
            wxyz=wxyz,
            position=position,
        )
        if self._on_select is not None:
            select = self._on_select

            @handle.on_click
            def _(_event: object) -> None:
                select(record)

        self._handles[key] = handle

    def add_live(self, record: ImageRecord) -> None:
        """:meth:`add` for the live view: a drone's new flight replaces its previous flight's
        frusta (the live view shows the flights in progress, not every flight since start)."""
        previous = self._live_flights.get(record.drone)
        if previous is not None and previous != record.flight:
            self.drop_flight(previous)
        self._live_flights[record.drone] = record.flight
        self.add(record)

    def drop_flight(self, flight_id: str) -> None:
        """Remove one flight's frusta."""
        prefix = f"{ROOT}/{flight_id}/"
        for key in [k for k in self._handles if k.startswith(prefix)]:
            self._handles.pop(key).remove()
            if self.selected == key:
                self.selected = None

    def show(self, records: list[ImageRecord]) -> None:
        """Exactly these images' frusta (others removed)."""
        self.clear()
        for record in records:
            self.add(record)

    def clear(self) -> None:
        for handle in self._handles.values():
            handle.remove()
        self._handles.clear()
        self.selected = None
