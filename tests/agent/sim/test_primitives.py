"""Ray casting against hand-computed hits."""

from __future__ import annotations

import numpy as np
import pytest

from agent.sim.builder import WorldBuilder, rot_z
from agent.sim.primitives import AxisBoxes, Boxes, Cylinders, Spheres
from agent.sim.world import MATERIAL_GLOSSY, MATERIAL_MATTE, MATERIAL_NONE


def _rays(
    origins: list[list[float]], directions: list[list[int]] | list[list[float]]
) -> tuple[np.ndarray, ...]:
    d = np.array(directions, dtype=float)
    return np.array(origins, dtype=float), d / np.linalg.norm(d, axis=1, keepdims=True)


def test_floor_box_is_hit_at_its_height_along_slanted_rays() -> None:
    floor = AxisBoxes(np.array([[-50.0, -50.0, -1.0]]), np.array([[50.0, 50.0, 0.0]]))
    origins, dirs = _rays([[0, 0, 2.0]] * 3, [[0, 0, -1], [1, 0, -1], [0, 1, 1]])
    ranges, index = floor.cast(origins, dirs)
    assert ranges[0] == pytest.approx(2.0)
    assert ranges[1] == pytest.approx(2.0 * np.sqrt(2.0))
    assert np.isinf(ranges[2]) and index[2] == -1


def test_box_faces_and_nearest_of_two_boxes() -> None:
    boxes = AxisBoxes(
        np.array([[4.0, -1.0, -1.0], [9.0, -1.0, -1.0]]), np.array([[6.0, 1.0, 1.0], [10.0, 1, 1]])
    )
    origins, dirs = _rays(
        [[0, 0, 0], [0, 0.5, 0], [20, 0, 0], [0, 3, 0]], [[1, 0, 0]] * 2 + [[-1, 0, 0], [1, 0, 0]]
    )
    ranges, index = boxes.cast(origins, dirs)
    np.testing.assert_allclose(ranges[:3], [4.0, 4.0, 10.0])
    assert list(index[:3]) == [0, 0, 1]
    assert np.isinf(ranges[3])


def test_oriented_box_rotated_45_degrees_is_hit_at_its_corner() -> None:
    box = Boxes(np.array([[5.0, 0.0, 0.0]]), rot_z(np.pi / 4)[None], np.array([[1.0, 1.0, 1.0]]))
    origins, dirs = _rays([[0, 0, 0]], [[1, 0, 0]])
    ranges, _ = box.cast(origins, dirs)
    assert ranges[0] == pytest.approx(5.0 - np.sqrt(2.0))


def test_cylinder_side_cap_and_miss() -> None:
    cyl = Cylinders(
        np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([10.0]), np.array([2.0])
    )
    origins, dirs = _rays(
        [[5, 0, 10], [-3, 0.5, 0], [12, 0, 0], [5, 0, 10]],
        [[0, 0, -1], [1, 0, 0], [1, 0, 0], [1, 0, 0]],
    )
    ranges, _ = cyl.cast(origins, dirs)
    np.testing.assert_allclose(ranges[:2], [8.0, 3.0])  # top of the side, then the x = 0 cap
    assert np.isinf(ranges[2]) and np.isinf(ranges[3])


def test_moving_cylinder_is_hit_where_it_is_at_each_ray() -> None:
    cyl = Cylinders(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([2.0]), np.array([0.5]))
    origins, dirs = _rays([[0, 0, 1.0]] * 2, [[1, 0, 0]] * 2)
    bases = np.array([[3.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
    ranges = cyl.cast_pairs(origins, dirs, np.zeros(2, dtype=np.intp), bases)
    np.testing.assert_allclose(ranges, [2.5, 5.5])


def test_sphere_hit_from_outside() -> None:
    sph = Spheres(np.array([[0.0, 0.0, 5.0]]), np.array([1.0]))
    origins, dirs = _rays([[0, 0, 0], [0, 2, 0]], [[0, 0, 1], [0, 0, 1]])
    ranges, _ = sph.cast(origins, dirs)
    assert ranges[0] == pytest.approx(4.0)
    assert np.isinf(ranges[1])


def test_world_reports_nearest_hit_and_its_material() -> None:
    b = WorldBuilder()
    b.box((-20.0, -20.0, -1.0), (20.0, 20.0, 0.0), MATERIAL_MATTE)
    b.sphere((0.0, 0.0, 3.0), 1.0, MATERIAL_GLOSSY)
    world = b.build()
    origins, dirs = _rays([[0, 0, 6.0], [5, 0, 6.0], [0, 0, 6.0]], [[0, 0, -1]] * 2 + [[0, 0, 1]])
    ranges, material = world.cast(origins, dirs, np.zeros(3))
    np.testing.assert_allclose(ranges[:2], [2.0, 6.0])
    assert list(material) == [MATERIAL_GLOSSY, MATERIAL_MATTE, MATERIAL_NONE]
    assert np.isinf(ranges[2])


def test_world_culling_keeps_every_hit_of_a_dense_fan() -> None:
    """The culled cast equals the brute-force cast over a fan of rays at thin trusses."""
    b = WorldBuilder()
    for x in np.arange(-20.0, 21.0, 2.5):
        b.box((x - 0.05, -30.0, 10.0), (x + 0.05, 30.0, 10.3), MATERIAL_MATTE)
    world = b.build()
    angles = np.linspace(-1.4, 1.4, 1081)
    dirs = np.stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)], axis=1)
    origins = np.zeros_like(dirs)
    culled, _ = world.cast(origins, dirs, np.zeros(len(dirs)))
    brute, _ = AxisBoxes(world.groups[0].lows, world.groups[0].highs).cast(origins, dirs)
    np.testing.assert_array_equal(culled, brute)
    assert np.isfinite(culled).sum() > 20


def test_distance_to_box_and_cylinder() -> None:
    boxes = AxisBoxes(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(
        boxes.distance(np.array([[3.0, 0.5, 0.5], [0.5, 0.5, 0.5]])), [2.0, 0.0]
    )
    cyl = Cylinders(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([2.0]), np.array([1.0]))
    np.testing.assert_allclose(
        cyl.distance(np.array([[4.0, 0.0, 1.0], [0.0, 0.0, 5.0]])), [3.0, 3.0]
    )
