"""geometry_msgs: vectors, points, quaternions (x, y, z, w), poses, twists and transforms."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from shared.msgs.spec import Message, message
from shared.msgs.std import Header

COVARIANCE_6X6_SIZE = 36


def _covariance_6x6() -> npt.NDArray[np.float64]:
    return np.zeros(COVARIANCE_6X6_SIZE, dtype=np.float64)


@message("geometry_msgs/msg/Vector3", "float64 x\nfloat64 y\nfloat64 z")
@dataclass(slots=True, eq=False)
class Vector3(Message):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@message("geometry_msgs/msg/Point", "float64 x\nfloat64 y\nfloat64 z")
@dataclass(slots=True, eq=False)
class Point(Message):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@message("geometry_msgs/msg/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1")
@dataclass(slots=True, eq=False)
class Quaternion(Message):
    """Scalar-last (x, y, z, w), identity by default as in ROS 2."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


@message("geometry_msgs/msg/Pose", "Point position\nQuaternion orientation")
@dataclass(slots=True, eq=False)
class Pose(Message):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@message("geometry_msgs/msg/PoseWithCovariance", "Pose pose\nfloat64[36] covariance")
@dataclass(slots=True, eq=False)
class PoseWithCovariance(Message):
    """``covariance``: row-major 6×6 over (x, y, z, rot x, rot y, rot z)."""

    pose: Pose = field(default_factory=Pose)
    covariance: npt.NDArray[np.float64] = field(default_factory=_covariance_6x6)


@message("geometry_msgs/msg/Twist", "Vector3 linear\nVector3 angular")
@dataclass(slots=True, eq=False)
class Twist(Message):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@message("geometry_msgs/msg/TwistWithCovariance", "Twist twist\nfloat64[36] covariance")
@dataclass(slots=True, eq=False)
class TwistWithCovariance(Message):
    twist: Twist = field(default_factory=Twist)
    covariance: npt.NDArray[np.float64] = field(default_factory=_covariance_6x6)


@message("geometry_msgs/msg/Transform", "Vector3 translation\nQuaternion rotation")
@dataclass(slots=True, eq=False)
class Transform(Message):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@message(
    "geometry_msgs/msg/TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\nTransform transform",
)
@dataclass(slots=True, eq=False)
class TransformStamped(Message):
    """``transform`` is T_parent_child: ``header.frame_id`` → ``child_frame_id``."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@message("geometry_msgs/msg/PoseStamped", "std_msgs/Header header\nPose pose")
@dataclass(slots=True, eq=False)
class PoseStamped(Message):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)
