"""Accumulates primitives (with materials) and freezes them into a :class:`World`."""

from __future__ import annotations

import numpy as np

from agent.sim.primitives import AxisBoxes, Boxes, Cylinders, FloatArray, Spheres
from agent.sim.world import MaterialArray, PrimitiveGroup, Walker, World


def rot_z(angle_rad: float) -> FloatArray:
    """Rotation about z by ``angle_rad`` (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle_rad: float) -> FloatArray:
    """Rotation about y by ``angle_rad`` (3, 3)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class WorldBuilder:
    """Collects boxes, cylinders, spheres and walkers; :meth:`build` batches them."""

    def __init__(self) -> None:
        self._boxes: list[tuple[FloatArray, FloatArray, FloatArray, int]] = []
        self._cylinders: list[tuple[FloatArray, FloatArray, float, float, int]] = []
        self._spheres: list[tuple[FloatArray, float, int]] = []
        self._walkers: list[Walker] = []

    def box(
        self, low: tuple[float, float, float], high: tuple[float, float, float], material: int
    ) -> None:
        """Axis-aligned box from its lower and upper corners (m)."""
        lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        self._boxes.append(((lo + hi) / 2.0, np.eye(3), (hi - lo) / 2.0, material))

    def oriented_box(
        self,
        centre: tuple[float, float, float],
        rotation: FloatArray,
        size: tuple[float, float, float],
        material: int,
    ) -> None:
        """Box of full ``size`` (m) along its own axes, R_world_box = ``rotation``."""
        half = np.asarray(size, dtype=float) / 2.0
        self._boxes.append((np.asarray(centre, dtype=float), rotation, half, material))

    def cylinder(
        self,
        base: tuple[float, float, float],
        axis: tuple[float, float, float],
        length_m: float,
        radius_m: float,
        material: int,
    ) -> None:
        """Capped cylinder from ``base`` along ``axis`` (normalised here)."""
        a = np.asarray(axis, dtype=float)
        self._cylinders.append(
            (np.asarray(base, dtype=float), a / np.linalg.norm(a), length_m, radius_m, material)
        )

    def sphere(self, centre: tuple[float, float, float], radius_m: float, material: int) -> None:
        """Sphere."""
        self._spheres.append((np.asarray(centre, dtype=float), radius_m, material))

    def walker(self, walker: Walker) -> None:
        """A moving person."""
        self._walkers.append(walker)

    def build(self) -> World:
        """Freeze into a :class:`World` with one array per primitive kind."""
        aligned = [b for b in self._boxes if np.allclose(b[1], np.eye(3))]
        oriented = [b for b in self._boxes if not np.allclose(b[1], np.eye(3))]
        aabbs = AxisBoxes(
            np.array([b[0] - b[2] for b in aligned]).reshape(-1, 3),
            np.array([b[0] + b[2] for b in aligned]).reshape(-1, 3),
        )
        obbs = Boxes(
            np.array([b[0] for b in oriented]).reshape(-1, 3),
            np.array([b[1] for b in oriented]).reshape(-1, 3, 3),
            np.array([b[2] for b in oriented]).reshape(-1, 3),
        )
        cylinders = Cylinders(
            np.array([c[0] for c in self._cylinders]).reshape(-1, 3),
            np.array([c[1] for c in self._cylinders]).reshape(-1, 3),
            np.array([c[2] for c in self._cylinders], dtype=float),
            np.array([c[3] for c in self._cylinders], dtype=float),
        )
        spheres = Spheres(
            np.array([s[0] for s in self._spheres]).reshape(-1, 3),
            np.array([s[1] for s in self._spheres], dtype=float),
        )

        def mats(values: list[int]) -> MaterialArray:
            return np.array(values, dtype=np.int8)

        groups = (
            PrimitiveGroup(aabbs, mats([b[3] for b in aligned])),
            PrimitiveGroup(obbs, mats([b[3] for b in oriented])),
            PrimitiveGroup(cylinders, mats([c[4] for c in self._cylinders])),
            PrimitiveGroup(spheres, mats([s[2] for s in self._spheres])),
        )
        return World(groups=groups, walkers=tuple(self._walkers))
