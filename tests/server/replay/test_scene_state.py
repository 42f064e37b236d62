"""The shared 3D scene jumps to a replay state with the live drawing code: a seek back shortens
the trajectory and drops a sweep that did not exist yet; the map is redrawn at most 1 Hz."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from server.viz.cloud import VoxelMap
from server.viz.scene import DroneScene
from shared.conversions import odometry_msg
from shared.se3 import from_rotvec_translation
from shared.topics import TOPIC_TAM_POSE, TOPIC_TAM_SWEEP
from tests.e2e.conftest import hangar_sweep


@pytest.fixture
def scene() -> Iterator[DroneScene]:
    opened = DroneScene()
    try:
        yield opened
    finally:
        opened.stop()


def _line(n: int) -> np.ndarray:
    return np.stack([np.arange(n) * 0.5, np.zeros(n), np.ones(n)], axis=1).astype(np.float32)


def test_show_state_jumps_forward_and_back(scene: DroneScene) -> None:
    vmap = VoxelMap()
    vmap.add(_line(50) * 3.0, 1)
    pose = (np.array([4.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    scene.show_state("d1", pose, _line(10), _line(5), _line(30), vmap)
    view = scene._drones["d1"]
    np.testing.assert_allclose(view.body.position, (4.0, 0.0, 1.0))
    assert len(scene._handles["d1/tam_path"].points) == 9  # type: ignore[attr-defined]
    assert len(scene._handles["d1/sweep"].points) == 30  # type: ignore[attr-defined]
    assert len(scene._handles["d1/map"].points) == 50  # type: ignore[attr-defined]

    # Back to the very start: one pose, no sweep yet, an empty map.
    start = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    scene.show_state("d1", start, _line(1), _line(1), None, VoxelMap())
    assert "d1/sweep" not in scene._handles and "d1/tam_path" not in scene._handles
    assert len(scene._handles["d1/map"].points) == 0  # type: ignore[attr-defined]
    np.testing.assert_allclose(view.body.position, (0.0, 0.0, 0.0))

    # Playback goes on from there through the live listener path.
    for i in range(1, 4):
        T = from_rotvec_translation((0.0, 0.0, 0.0), (float(i), 0.0, 1.0))
        scene.on_message("d1", TOPIC_TAM_POSE, odometry_msg(i, T))
    scene.flush()
    assert len(view.tam_trace) == 4


def test_map_redrawn_at_most_once_a_second(scene: DroneScene) -> None:
    scene.on_message("d1", TOPIC_TAM_SWEEP, hangar_sweep(0))
    first = scene._handles["d1/map"]
    moved = hangar_sweep(1)
    points = np.frombuffer(moved.data, np.float32).reshape(-1, 3) + np.float32(20.0)
    moved.data = points.tobytes()
    scene.on_message("d1", TOPIC_TAM_SWEEP, moved)  # 10x replay: the next sweep at once
    view = scene._drones["d1"]
    assert scene._handles["d1/map"] is first and view.map_dirty
    assert len(view.map) > len(first.points)  # type: ignore[attr-defined]
    view.last_map_draw_s -= 1.0  # a second later
    scene.flush()
    assert not view.map_dirty
    assert len(scene._handles["d1/map"].points) == len(view.map)  # type: ignore[attr-defined]
