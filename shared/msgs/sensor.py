"""sensor_msgs: LaserScan, JointState, Imu, PointField, PointCloud2, CompressedImage."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from shared.msgs.geometry import Quaternion, Vector3
from shared.msgs.spec import Message, message
from shared.msgs.std import Header

COVARIANCE_3X3_SIZE = 9


def _float32s() -> npt.NDArray[np.float32]:
    return np.zeros(0, dtype=np.float32)


def _float64s() -> npt.NDArray[np.float64]:
    return np.zeros(0, dtype=np.float64)


def _covariance_3x3() -> npt.NDArray[np.float64]:
    return np.zeros(COVARIANCE_3X3_SIZE, dtype=np.float64)


@message(
    "sensor_msgs/msg/LaserScan",
    """
    std_msgs/Header header
    float32 angle_min
    float32 angle_max
    float32 angle_increment
    float32 time_increment
    float32 scan_time
    float32 range_min
    float32 range_max
    float32[] ranges
    float32[] intensities
    """,
)
@dataclass(slots=True, eq=False)
class LaserScan(Message):
    """Angles in rad, times in s, ranges in m (no return = +inf, REP-117)."""

    header: Header = field(default_factory=Header)
    angle_min: float = 0.0
    angle_max: float = 0.0
    angle_increment: float = 0.0
    time_increment: float = 0.0
    scan_time: float = 0.0
    range_min: float = 0.0
    range_max: float = 0.0
    ranges: npt.NDArray[np.float32] = field(default_factory=_float32s)
    intensities: npt.NDArray[np.float32] = field(default_factory=_float32s)


@message(
    "sensor_msgs/msg/JointState",
    """
    std_msgs/Header header
    string[] name
    float64[] position
    float64[] velocity
    float64[] effort
    """,
)
@dataclass(slots=True, eq=False)
class JointState(Message):
    """Positions in rad, velocities in rad/s, efforts in N·m; one entry per ``name``."""

    header: Header = field(default_factory=Header)
    name: list[str] = field(default_factory=list)
    position: npt.NDArray[np.float64] = field(default_factory=_float64s)
    velocity: npt.NDArray[np.float64] = field(default_factory=_float64s)
    effort: npt.NDArray[np.float64] = field(default_factory=_float64s)


@message(
    "sensor_msgs/msg/Imu",
    """
    std_msgs/Header header
    geometry_msgs/Quaternion orientation
    float64[9] orientation_covariance
    geometry_msgs/Vector3 angular_velocity
    float64[9] angular_velocity_covariance
    geometry_msgs/Vector3 linear_acceleration
    float64[9] linear_acceleration_covariance
    """,
)
@dataclass(slots=True, eq=False)
class Imu(Message):
    """Angular velocity in rad/s, linear acceleration in m/s²; covariances row-major 3×3."""

    header: Header = field(default_factory=Header)
    orientation: Quaternion = field(default_factory=Quaternion)
    orientation_covariance: npt.NDArray[np.float64] = field(default_factory=_covariance_3x3)
    angular_velocity: Vector3 = field(default_factory=Vector3)
    angular_velocity_covariance: npt.NDArray[np.float64] = field(default_factory=_covariance_3x3)
    linear_acceleration: Vector3 = field(default_factory=Vector3)
    linear_acceleration_covariance: npt.NDArray[np.float64] = field(default_factory=_covariance_3x3)


@message(
    "sensor_msgs/msg/PointField",
    """
    uint8 INT8=1
    uint8 UINT8=2
    uint8 INT16=3
    uint8 UINT16=4
    uint8 INT32=5
    uint8 UINT32=6
    uint8 FLOAT32=7
    uint8 FLOAT64=8
    string name
    uint32 offset
    uint8 datatype
    uint32 count
    """,
)
@dataclass(slots=True, eq=False)
class PointField(Message):
    INT8: ClassVar[int] = 1
    UINT8: ClassVar[int] = 2
    INT16: ClassVar[int] = 3
    UINT16: ClassVar[int] = 4
    INT32: ClassVar[int] = 5
    UINT32: ClassVar[int] = 6
    FLOAT32: ClassVar[int] = 7
    FLOAT64: ClassVar[int] = 8

    name: str = ""
    offset: int = 0
    datatype: int = 0
    count: int = 0


@message(
    "sensor_msgs/msg/PointCloud2",
    """
    std_msgs/Header header
    uint32 height
    uint32 width
    PointField[] fields
    bool is_bigendian
    uint32 point_step
    uint32 row_step
    uint8[] data
    bool is_dense
    """,
)
@dataclass(slots=True, eq=False)
class PointCloud2(Message):
    header: Header = field(default_factory=Header)
    height: int = 0
    width: int = 0
    fields: list[PointField] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: int = 0
    row_step: int = 0
    data: bytes = b""
    is_dense: bool = False


@message(
    "sensor_msgs/msg/CompressedImage",
    "std_msgs/Header header\nstring format\nuint8[] data",
)
@dataclass(slots=True, eq=False)
class CompressedImage(Message):
    """``format`` e.g. ``"jpeg"``; ``header.stamp`` is the exposure time."""

    header: Header = field(default_factory=Header)
    format: str = ""
    data: bytes = b""
