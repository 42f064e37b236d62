"""builtin_interfaces/Time and std_msgs/Header."""

from __future__ import annotations

from dataclasses import dataclass, field

from shared.msgs.spec import Message, message
from shared.timeutil import join_stamp_ns, split_stamp_ns


@message("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec")
@dataclass(slots=True, eq=False)
class Time(Message):
    """A ROS 2 stamp; inside the project convert to epoch nanoseconds with :meth:`to_ns`."""

    sec: int = 0
    nanosec: int = 0

    @classmethod
    def from_ns(cls, stamp_ns: int) -> Time:
        """Epoch nanoseconds → ``Time``."""
        sec, nanosec = split_stamp_ns(stamp_ns)
        return cls(sec, nanosec)

    def to_ns(self) -> int:
        """``Time`` → epoch nanoseconds."""
        return join_stamp_ns(self.sec, self.nanosec)


@message("std_msgs/msg/Header", "builtin_interfaces/Time stamp\nstring frame_id")
@dataclass(slots=True, eq=False)
class Header(Message):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@message("std_msgs/msg/String", "string data")
@dataclass(slots=True, eq=False)
class String(Message):
    """A UTF-8 text (e.g. the JSON of an inspection image's tag on ``/tam/image_tag``)."""

    data: str = ""
