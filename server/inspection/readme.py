"""README.txt of the inspection zip: what is in it, the frames and the conventions."""

from __future__ import annotations

from server.inspection.records import ExportImage
from server.inspection.xmp import TAM_NS

README_TEMPLATE = """TAM pose-tagged inspection log
==============================

Flight: {flight_id}    Drone: {drone}    Images: {n_images} ({n_tagged} tagged, {n_exported} with
intrinsics in transforms.json / COLMAP)
Poses: {poses_source}

Contents
  images/           the images as received (JPEG); <stem>.xmp beside each is its XMP sidecar
  poses.csv         one row per image: name,time,x,y,z,qw,qx,qy,qz,frame,quality
  transforms.json   nerfstudio (tagged images with known intrinsics)
  colmap/           cameras.txt, images.txt, points3D.txt (empty): COLMAP text model
  README.txt        this file

Which images are where
  images/, poses.csv and the XMP sidecars hold every image. transforms.json and colmap/ hold the
  tagged images whose pinhole intrinsics are known: drone-camera images (the flight's camera
  record) and uploaded photos whose EXIF states a focal length (FocalLength x the focal-plane
  resolution, else FocalLengthIn35mmFilm with the image's longer side taken as 36 mm; principal
  point at the centre, no distortion: a nominal model, to be refined by the reconstruction).
  Each distinct set of intrinsics is its own COLMAP camera.
  Left out of transforms.json and colmap/:{left_out}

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


NO_INTRINSICS = "no intrinsics: no usable EXIF focal length, or not the drone camera's size"
POSES_LIVE = (
    "as the drone streamed them during the flight (each sweep matched once). Refining the\n"
    "       flight (Refine in the flight list) solves it again from the onboard log with hindsight."
)
POSES_REFINED = (
    "refined after the flight: solved again from the drone's onboard raw log with\n"
    "       hindsight (all sweeps at once), where that log covers the flight."
)


def left_out_reason(image: ExportImage) -> str | None:
    """Why an image is not in transforms.json / COLMAP (None if it is)."""
    if image.tag.T_odom_camera is None:
        return f"untagged: {image.tag.reason or 'no pose'}"
    return NO_INTRINSICS if image.intrinsics is None else None


def readme_text(
    flight_id: str, drone: str, images: list[ExportImage], poses_source: str = POSES_LIVE
) -> str:
    """The README of a zip of ``images``, listing those left out of transforms.json / COLMAP;
    ``poses_source`` says which trajectory the poses come from."""
    left_out = [(i.name, r) for i in images if (r := left_out_reason(i)) is not None]
    lines = "".join(f"\n    {name}  {reason}" for name, reason in left_out)
    return README_TEMPLATE.format(
        flight_id=flight_id,
        drone=drone,
        n_images=len(images),
        n_tagged=sum(i.tag.T_odom_camera is not None for i in images),
        n_exported=len(images) - len(left_out),
        left_out=lines or " none",
        tam_ns=TAM_NS,
        poses_source=poses_source,
    )
