"""Drone profiles: one YAML file per drone (devices, mounts, camera, zero angle, sensor figures,
odometry overrides), validated, documented field by field, recorded in every log."""

from agent.profile.derive import T_base_laser_mount, camera_model, odometry_config
from agent.profile.errors import ProfileError
from agent.profile.model import DroneProfile, Transform, ZeroAngle
from agent.profile.render import render_profile
from agent.profile.store import (
    PROFILE_METADATA,
    load_profile,
    parse_profile,
    profile_from_record,
    profile_hash,
    profile_record,
    save_profile,
)

__all__ = [
    "PROFILE_METADATA",
    "DroneProfile",
    "ProfileError",
    "T_base_laser_mount",
    "Transform",
    "ZeroAngle",
    "camera_model",
    "load_profile",
    "odometry_config",
    "parse_profile",
    "profile_from_record",
    "profile_hash",
    "profile_record",
    "render_profile",
    "save_profile",
]
