"""``tam profile check``: what a valid profile will make the agent do, and what to fix first."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agent.odometry.config import TamConfig
from agent.profile.derive import camera_model, odometry_config
from agent.profile.model import DroneProfile, Transform
from agent.profile.render import render_profile
from agent.profile.store import profile_hash

SPIN_AXIS_TOLERANCE_DEG = 5.0
"""The laser's spin axis (mount x) should point down within this: DESIGN's frames assume it, and
a mount far from it is more likely a sign error in rpy than a real mount."""


def _transform(t: Transform) -> str:
    xyz = ", ".join(f"{v:+.3f}" for v in t.xyz_m)
    rpy = ", ".join(f"{v:+.2f}" for v in t.rpy_deg)
    return f"xyz ({xyz}) m, rpy ({rpy})°"


def _differences(config: TamConfig) -> list[str]:
    """``section.key: value (default d)`` for every setting that is not the default."""
    default, actual = TamConfig().model_dump(), config.model_dump()
    lines = []
    for section, values in actual.items():
        for key, value in values.items():
            if value != default[section][key]:
                lines.append(f"  {section}.{key}: {value!r} (default {default[section][key]!r})")
    return lines


def describe_profile(profile: DroneProfile, path: Path) -> str:
    """A human summary: devices, transforms as the agent reads them, the zero angle, the sensor
    figures, the odometry settings that differ from the defaults, and warnings."""
    d = profile.devices
    warnings: list[str] = []
    lines = [
        f"profile {path} (sha256 {profile_hash(render_profile(profile))[:12]}): valid",
        f"drone {profile.drone_id}",
        f"  laser   Hokuyo UTM-30LX on {d.laser.port}",
        f"  servo   Dynamixel on {d.servo.port}, "
        + (f"protocol {d.servo.protocol}" if d.servo.protocol else "protocol 1, else 2")
        + f", id {d.servo.id}, {d.servo.baud} bit/s",
        f"  fc      MAVLink {d.fc.endpoint}",
        f"  camera  {d.camera.source or 'none'}",
    ]
    for port in (d.laser.port, d.servo.port):
        if not Path(port).exists():
            warnings.append(f"{port} is not present on this computer (fine if checked elsewhere)")
    T = profile.laser_mount.matrix()
    spin_axis = T[:3, 0]
    tilt_deg = math.degrees(math.acos(float(np.clip(-spin_axis[2], -1.0, 1.0))))
    lines.append(f"base_link → laser_mount: {_transform(profile.laser_mount)}")
    lines.append(
        f"  spin axis (mount x) in base_link ({spin_axis[0]:+.3f}, {spin_axis[1]:+.3f}, "
        f"{spin_axis[2]:+.3f}): {tilt_deg:.2f}° from straight down"
    )
    if tilt_deg > SPIN_AXIS_TOLERANCE_DEG:
        warnings.append(
            f"the laser's spin axis is {tilt_deg:.1f}° from straight down: check laser_mount's "
            "rpy (the mount's x axis must point down, e.g. rpy [0, 90, 0])"
        )
    model = camera_model(profile)
    if model is None:
        lines.append("camera model: none (photos will not be tagged with a camera pose)")
        if d.camera.source:
            warnings.append("devices.camera.source is set but there is no camera section")
    else:
        intrinsics, T_base_camera = model
        view = T_base_camera[:3, 2]
        below_deg = math.degrees(math.asin(float(np.clip(-view[2], -1.0, 1.0))))
        hfov = math.degrees(2.0 * math.atan(intrinsics.width / 2.0 / intrinsics.fx))
        assert profile.camera is not None
        lines.append(f"base_link → camera_optical: {_transform(profile.camera.mount)}")
        lines.append(
            f"  looks along ({view[0]:+.3f}, {view[1]:+.3f}, {view[2]:+.3f}), {below_deg:.1f}° "
            f"below the horizon; {intrinsics.width}×{intrinsics.height} px, fx {intrinsics.fx:g} "
            f"px (horizontal field of view {hfov:.1f}°)"
        )
    z = profile.zero_angle
    sigma = "" if z.sigma_rad is None else f" ± {math.degrees(z.sigma_rad):.3f}°"
    when = f", {z.date.isoformat()}" if z.date else ""
    who = f", by {z.by}" if z.by else ""
    lines.append(
        f"zero angle: {z.value_rad:.6f} rad ({math.degrees(z.value_rad):.3f}°{sigma}), "
        f"{z.source}{when}{who}; {len(z.history)} earlier values"
    )
    if not z.calibrated:
        warnings.append(
            "the zero angle is uncalibrated: fly the calibration manoeuvre (scenario "
            "'calibration' in the docs) and apply its result before inspection flights"
        )
    s = profile.sensors
    lines.append(
        f"sensors: laser range noise {s.laser.range_noise_m * 1000:.1f} mm; FC velocity bias "
        f"{s.fc.velocity_bias_sigma_m_s:.3f} m/s over {s.fc.velocity_bias_time_s:g} s, heading "
        f"walk {s.fc.heading_walk_deg_per_sqrt_s:.4f}°/√s; gyro "
        f"{s.gyro.noise_density_deg_s_sqrt_hz:.4f}°/s/√Hz"
    )
    changed = _differences(odometry_config(profile))
    lines.append("odometry settings that differ from the defaults (from the sensors, then "
                 "odometry:):" if changed else "odometry: the defaults")  # fmt: skip
    lines.extend(changed)
    lines.extend(["warnings:", *(f"  - {w}" for w in warnings)] if warnings else ["no warnings"])
    return "\n".join(lines) + "\n"
