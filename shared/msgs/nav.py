"""nav_msgs/Odometry, nav_msgs/Path and tf2_msgs/TFMessage."""

from __future__ import annotations

from dataclasses import dataclass, field

from shared.msgs.geometry import (
    PoseStamped,
    PoseWithCovariance,
    TransformStamped,
    TwistWithCovariance,
)
from shared.msgs.spec import Message, message
from shared.msgs.std import Header


@message(
    "nav_msgs/msg/Odometry",
    """
    std_msgs/Header header
    string child_frame_id
    geometry_msgs/PoseWithCovariance pose
    geometry_msgs/TwistWithCovariance twist
    """,
)
@dataclass(slots=True, eq=False)
class Odometry(Message):
    """Pose T_{header.frame_id}_{child_frame_id}; twist in ``child_frame_id`` (REP-105)."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@message("nav_msgs/msg/Path", "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses")
@dataclass(slots=True, eq=False)
class Path(Message):
    """Poses in ``header.frame_id``, each with its own stamp (oldest first)."""

    header: Header = field(default_factory=Header)
    poses: list[PoseStamped] = field(default_factory=list)


@message("tf2_msgs/msg/TFMessage", "geometry_msgs/TransformStamped[] transforms")
@dataclass(slots=True, eq=False)
class TFMessage(Message):
    transforms: list[TransformStamped] = field(default_factory=list)
