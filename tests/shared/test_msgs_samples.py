"""Sample messages of every type with awkward values (odd-length strings, NaN/inf, empties).

Imported by the codec and raw-log tests; holds no tests itself.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from shared import msgs

STAMP_NS = 1_700_000_123_456_789_012


def _f32(value: float) -> float:
    """A float32 scalar field holds only float32 values; round trips compare exactly."""
    return float(np.float32(value))


def _header(frame_id: str, offset_ns: int = 0) -> msgs.Header:
    return msgs.Header(stamp=msgs.Time.from_ns(STAMP_NS + offset_ns), frame_id=frame_id)


def _pose() -> msgs.Pose:
    return msgs.Pose(
        position=msgs.Point(1.5, -2.25, 3.0),
        orientation=msgs.Quaternion(0.1, -0.2, 0.3, 0.927),
    )


def _transform_stamped(child: str) -> msgs.TransformStamped:
    return msgs.TransformStamped(
        header=_header("base_link"),
        child_frame_id=child,
        transform=msgs.Transform(
            msgs.Vector3(0.1, 0.0, -0.05), msgs.Quaternion(0, 0.7071, 0, 0.7071)
        ),
    )


def sample_messages() -> list[Any]:
    """One or more non-trivial instances of every type in ``MESSAGE_TYPES``, plus defaults."""
    rng = np.random.default_rng(7)
    ranges = rng.uniform(0.1, 30.0, 1081).astype(np.float32)
    ranges[[3, 500]] = np.inf
    ranges[7] = np.nan
    covariance = np.arange(36, dtype=np.float64) * 0.5
    samples: list[Any] = [
        msgs.Time(sec=-5, nanosec=999_999_999),
        _header("odom"),
        msgs.Vector3(1.0, -0.0, 1e-300),
        msgs.Point(np.nan, np.inf, -np.inf),
        msgs.Quaternion(0.5, 0.5, 0.5, 0.5),
        _pose(),
        msgs.PoseWithCovariance(pose=_pose(), covariance=covariance),
        msgs.Twist(msgs.Vector3(1, 2, 3), msgs.Vector3(-1, -2, -3)),
        msgs.TwistWithCovariance(
            twist=msgs.Twist(msgs.Vector3(0.5, 0, 0)), covariance=covariance[::-1].copy()
        ),
        msgs.Transform(msgs.Vector3(1, 2, 3), msgs.Quaternion(0, 0, 1, 0)),
        _transform_stamped("laser_mount"),
        msgs.PoseStamped(header=_header("odom"), pose=_pose()),
        msgs.LaserScan(
            header=_header("laser"),
            angle_min=_f32(-2.356194),
            angle_max=_f32(2.356194),
            angle_increment=_f32(0.004363323),
            time_increment=_f32(0.025 / 1440),
            scan_time=_f32(0.025),
            range_min=_f32(0.1),
            range_max=_f32(30.0),
            ranges=ranges,
            intensities=rng.uniform(0, 4000, 1081).astype(np.float32),
        ),
        msgs.LaserScan(header=_header("lsr"), ranges=np.array([np.nan, np.inf], np.float32)),
        msgs.JointState(
            header=_header("a"),
            name=["laser_spin", "x"],
            position=np.array([1.25, 7.0]),
            velocity=np.array([np.pi, 0.0]),
        ),
        msgs.JointState(header=_header(""), name=["ab"], effort=np.array([0.5])),
        msgs.Imu(
            header=_header("imu_link"),
            orientation=msgs.Quaternion(0, 0, 0.3826834, 0.9238795),
            orientation_covariance=np.full(9, 0.01),
            angular_velocity=msgs.Vector3(0.01, -0.02, 0.5),
            angular_velocity_covariance=np.eye(3).ravel(),
            linear_acceleration=msgs.Vector3(0, 0, 9.81),
            linear_acceleration_covariance=np.arange(9.0),
        ),
        msgs.PointField(name="xyz", offset=3, datatype=msgs.PointField.FLOAT32, count=1),
        msgs.PointCloud2(
            header=_header("odom"),
            height=1,
            width=3,
            fields=[
                msgs.PointField("x", 0, msgs.PointField.FLOAT32, 1),
                msgs.PointField("y", 4, msgs.PointField.FLOAT32, 1),
                msgs.PointField("zz", 8, msgs.PointField.FLOAT32, 1),
            ],
            is_bigendian=False,
            point_step=12,
            row_step=36,
            data=rng.standard_normal(9).astype(np.float32).tobytes(),
            is_dense=True,
        ),
        msgs.PointCloud2(header=_header("odom"), data=b"\x01\x02\x03"),
        msgs.CompressedImage(
            header=_header("camera"), format="jpeg", data=b"\xff\xd8\xff\xe0 odd\xff\xd9"
        ),
        msgs.Odometry(
            header=_header("odom"),
            child_frame_id="base_link",
            pose=msgs.PoseWithCovariance(_pose(), covariance),
            twist=msgs.TwistWithCovariance(msgs.Twist(msgs.Vector3(1, 0, 0)), covariance),
        ),
        msgs.Path(
            header=_header("odom", 9),
            poses=[msgs.PoseStamped(header=_header("odom", k), pose=_pose()) for k in (1, 2, 3)],
        ),
        msgs.TFMessage(transforms=[_transform_stamped("laser_mount"), _transform_stamped("cam")]),
        msgs.KeyValue(key="rate_hz", value="40.0"),
        msgs.DiagnosticStatus(
            level=msgs.DiagnosticStatus.WARN,
            name="laser",
            message="checksum errors",
            hardware_id="UTM-30LX",
            values=[msgs.KeyValue("errors", "3"), msgs.KeyValue("rate", "39.5 Hz")],
        ),
        msgs.DiagnosticArray(
            header=_header("", 5),
            status=[
                msgs.DiagnosticStatus(level=msgs.DiagnosticStatus.OK, name="motor"),
                msgs.DiagnosticStatus(level=msgs.DiagnosticStatus.ERROR, name="fc", message="é"),
            ],
        ),
    ]
    samples += [cls() for cls in msgs.MESSAGE_TYPES.values()]
    return samples


def to_plain(value: Any) -> Any:
    """A message as the nested dicts/lists ``mcap_ros2``'s serializer accepts."""
    if isinstance(value, msgs.Message):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}  # type: ignore[arg-type]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list):
        return [to_plain(v) for v in value]
    return value
