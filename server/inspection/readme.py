"""README.txt of the inspection zip: what is in it, the frames and the conventions."""

from __future__ import annotations

from server.inspection.xmp import TAM_NS

README_TEMPLATE = """TAM pose-tagged inspection log
==============================

Flight: {flight_id}    Drone: {drone}    Images: {n_images} ({n_tagged} tagged, {n_exported} with
intrinsics in transforms.json / COLMAP)

Contents
  images/           the images as received (JPEG); <stem>.xmp beside each is its XMP sidecar
  poses.csv         one row per image: name,time,x,y,z,qw,qx,qy,qz,frame,quality
  transforms.json   nerfstudio (tagged images with known intrinsics)
  colmap/           cameras.txt, images.txt, points3D.txt (empty): COLMAP text model
  README.txt        this file

Frames
  odom        the fixed world frame of the flight: x towards the hangar door, y left, z up
              (REP-103), metres. Every pose in this zip is in odom.
  base_link   the drone body: x forward, y left, z up.
  camera      the camera's OpenCV optical frame: x right, y down, z forward (viewing direction).

Conventions
  time        exposure time, seconds since the Unix epoch (UTC), 9 decimals (ns); empty if unknown.
  poses.csv   camera-to-odom: position x y z (m) of the camera centre and unit quaternion
              qw qx qy qz (scalar first) rotating camera (OpenCV) coordinates into odom.
  XMP         the same pose in namespace tam = {tam_ns}: tam:Time, tam:Frame, tam:Quality,
              tam:Position "x y z", tam:Orientation "qw qx qy qz", tam:Reason (untagged only).
  nerfstudio  transform_matrix is camera-to-world in the OpenGL convention (camera looks down -z,
              y up): our OpenCV pose times diag(1, -1, -1, 1). fl_x fl_y cx cy in pixels.
  COLMAP      images.txt holds world-to-camera (x_cam = R x_odom + t) as QW QX QY QZ TX TY TZ,
              OpenCV optical frame; PINHOLE cameras fx fy cx cy in pixels.
  pixels      (0, 0) is the top-left corner of the top-left pixel (COLMAP / nerfstudio); the
              centre of pixel (col, row) is (col + 0.5, row + 0.5).
  quality     interpolated: the drone pose was interpolated (SE(3): slerp + lerp) between two
              corrected poses around the exposure; extrapolated: carried on from the nearest poses
              (<= 0.5 s away); untagged: no pose (reason in the XMP), empty pose fields.
"""


def readme_text(flight_id: str, drone: str, n_images: int, n_tagged: int, n_exported: int) -> str:
    return README_TEMPLATE.format(
        flight_id=flight_id,
        drone=drone,
        n_images=n_images,
        n_tagged=n_tagged,
        n_exported=n_exported,
        tam_ns=TAM_NS,
    )
