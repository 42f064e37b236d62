"""The sim camera's picture: size, JPEG + EXIF time, the marker where the camera model says."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from agent.camera.exif import read_exposure
from agent.camera.render import find_marker_px
from agent.camera.sim_camera import SimCamera
from agent.sim.simulator import HangarSimulator
from agent.sim.world import MATERIAL_GLOSSY
from shared import camera

MARKER_TOLERANCE_PX = 1.5


def _decode(jpeg: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(jpeg)) as image:
        return np.asarray(image.convert("RGB"))


def test_sim_capture_is_a_640x480_jpeg_stamped_with_its_exposure(
    marker_camera: SimCamera, exposure_ns: int
) -> None:
    capture = marker_camera.capture_at(exposure_ns)
    rgb = _decode(capture.jpeg)
    assert rgb.shape == (480, 640, 3)
    assert capture.exposure_ns == exposure_ns
    exposure = read_exposure(capture.jpeg)
    assert exposure.usable and exposure.stamp_ns == exposure_ns
    assert rgb.std() > 20.0  # shaded scene, not a flat fill


def test_marker_appears_where_the_pinhole_model_projects_it(
    marker_camera: SimCamera, exposure_ns: int
) -> None:
    rgb = _decode(marker_camera.capture_at(exposure_ns).jpeg)
    found = find_marker_px(rgb)
    assert found is not None
    marker = marker_camera.renderer.markers[0]
    T_odom_camera = marker_camera.T_odom_camera_true(exposure_ns)
    uv, depth = camera.project(marker_camera.intrinsics, T_odom_camera, [marker.centre_odom])
    assert depth[0] > 0
    assert np.hypot(*(np.asarray(found) - uv[0])) < MARKER_TOLERANCE_PX
    # right and up of the optical axis in the camera → right of and above the image centre
    assert found[0] > 320 and found[1] < 240


def test_different_poses_give_different_pictures(orbit_sim: HangarSimulator) -> None:
    cam = SimCamera(orbit_sim)
    one = cam.renderer.render(cam.T_odom_camera_true(orbit_sim.start_ns))
    two = cam.renderer.render(cam.T_odom_camera_true(orbit_sim.start_ns + 30 * 10**9))
    assert np.abs(one.astype(int) - two.astype(int)).mean() > 10.0


def test_the_aircraft_is_in_view_when_the_drone_faces_it(orbit_sim: HangarSimulator) -> None:
    """The orbit faces the aircraft: the centre pixel's ray hits glossy skin, not the hangar."""
    cam = SimCamera(orbit_sim)
    T = cam.T_odom_camera_true(orbit_sim.start_ns + 20 * 10**9)
    centre_ray = T[:3, :3] @ np.array([0.0, 0.0, 1.0])
    _, material = orbit_sim.world.cast(T[None, :3, 3], centre_ray[None], np.zeros(1))
    assert material[0] == MATERIAL_GLOSSY
