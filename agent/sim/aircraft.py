"""An airliner-sized aircraft (≈ A320: 35 m long, 34 m span) built from primitives.

The aircraft sits centred at the odom origin, nose towards +x (the open hangar door).
Skin is glossy; the landing gear is matte.
"""

from __future__ import annotations

import numpy as np

from agent.sim.builder import WorldBuilder, rot_y, rot_z
from agent.sim.world import MATERIAL_GLOSSY, MATERIAL_MATTE

FUSELAGE_RADIUS_M = 2.0
FUSELAGE_AXIS_Z_M = 4.0
FUSELAGE_CYLINDER_HALF_LENGTH_M = 15.5
"""Cylinder part; hemispherical nose and tail caps add one radius at each end (35 m total)."""
NOSE_X_M = FUSELAGE_CYLINDER_HALF_LENGTH_M + FUSELAGE_RADIUS_M
TAIL_X_M = -NOSE_X_M

WING_ROOT_Y_M = 1.5
WING_TIP_Y_M = 17.0
WING_ROOT_CENTRE_X_M = 2.5
WING_CHORD_M = 5.0
WING_THICKNESS_M = 0.4
WING_Z_M = 2.8
WING_SWEEP_RAD = np.deg2rad(25.0)

STABILISER_ROOT_Y_M = 1.0
STABILISER_TIP_Y_M = 6.5
STABILISER_ROOT_CENTRE_X_M = -14.0
STABILISER_CHORD_M = 3.0
STABILISER_THICKNESS_M = 0.25
STABILISER_Z_M = 5.0
STABILISER_SWEEP_RAD = np.deg2rad(30.0)

FIN_ROOT_Z_M = 5.5
FIN_TOP_Z_M = 12.0
FIN_ROOT_CENTRE_X_M = -13.5
FIN_CHORD_M = 4.0
FIN_THICKNESS_M = 0.3
FIN_SWEEP_RAD = np.deg2rad(35.0)

ENGINE_Y_M = 5.5
ENGINE_Z_M = 1.6
ENGINE_RADIUS_M = 1.0
ENGINE_LENGTH_M = 4.0
ENGINE_REAR_X_M = 0.5


def _swept_surface(
    builder: WorldBuilder,
    root_y: float,
    tip_y: float,
    root_centre_x: float,
    chord: float,
    thickness: float,
    z: float,
    sweep_rad: float,
) -> None:
    """A pair of mirrored thin boxes swept back by ``sweep_rad``."""
    span = tip_y - root_y
    mid_y = (root_y + tip_y) / 2.0
    mid_x = root_centre_x - np.tan(sweep_rad) * (mid_y - root_y)
    length = span / np.cos(sweep_rad)
    for side in (1.0, -1.0):
        builder.oriented_box(
            (mid_x, side * mid_y, z),
            rot_z(side * sweep_rad),
            (chord, length, thickness),
            MATERIAL_GLOSSY,
        )


def add_aircraft(builder: WorldBuilder) -> None:
    """Fuselage, wings, stabilisers, fin, engines and landing gear."""
    half = FUSELAGE_CYLINDER_HALF_LENGTH_M
    builder.cylinder(
        (-half, 0.0, FUSELAGE_AXIS_Z_M), (1.0, 0.0, 0.0), 2 * half, FUSELAGE_RADIUS_M,
        MATERIAL_GLOSSY,
    )  # fmt: skip
    for end_x in (half, -half):
        builder.sphere((end_x, 0.0, FUSELAGE_AXIS_Z_M), FUSELAGE_RADIUS_M, MATERIAL_GLOSSY)
    _swept_surface(
        builder, WING_ROOT_Y_M, WING_TIP_Y_M, WING_ROOT_CENTRE_X_M, WING_CHORD_M,
        WING_THICKNESS_M, WING_Z_M, WING_SWEEP_RAD,
    )  # fmt: skip
    _swept_surface(
        builder, STABILISER_ROOT_Y_M, STABILISER_TIP_Y_M, STABILISER_ROOT_CENTRE_X_M,
        STABILISER_CHORD_M, STABILISER_THICKNESS_M, STABILISER_Z_M, STABILISER_SWEEP_RAD,
    )  # fmt: skip
    fin_height = FIN_TOP_Z_M - FIN_ROOT_Z_M
    fin_mid_z = (FIN_ROOT_Z_M + FIN_TOP_Z_M) / 2.0
    fin_mid_x = FIN_ROOT_CENTRE_X_M - np.tan(FIN_SWEEP_RAD) * fin_height / 2.0
    builder.oriented_box(
        (fin_mid_x, 0.0, fin_mid_z),
        rot_y(-FIN_SWEEP_RAD),
        (FIN_CHORD_M, FIN_THICKNESS_M, fin_height / np.cos(FIN_SWEEP_RAD)),
        MATERIAL_GLOSSY,
    )
    for side in (1.0, -1.0):
        builder.cylinder(
            (ENGINE_REAR_X_M, side * ENGINE_Y_M, ENGINE_Z_M), (1.0, 0.0, 0.0), ENGINE_LENGTH_M,
            ENGINE_RADIUS_M, MATERIAL_GLOSSY,
        )  # fmt: skip
    _add_landing_gear(builder)


def _add_landing_gear(builder: WorldBuilder) -> None:
    """Nose gear and two main gears: struts (vertical cylinders) and wheels (along y)."""
    up = (0.0, 0.0, 1.0)
    builder.cylinder((12.0, 0.0, 0.0), up, 2.3, 0.15, MATERIAL_MATTE)
    builder.cylinder((12.0, -0.3, 0.4), (0.0, 1.0, 0.0), 0.6, 0.4, MATERIAL_MATTE)
    for side in (1.0, -1.0):
        builder.cylinder((-1.0, side * 3.5, 0.0), up, 2.8, 0.2, MATERIAL_MATTE)
        builder.cylinder((-1.0, side * 3.5 - 0.5, 0.6), (0.0, 1.0, 0.0), 1.0, 0.6, MATERIAL_MATTE)
