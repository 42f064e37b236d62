"""diagnostic_msgs: KeyValue, DiagnosticStatus, DiagnosticArray (the ``/tam/status`` topic)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from shared.msgs.spec import Message, message
from shared.msgs.std import Header


@message("diagnostic_msgs/msg/KeyValue", "string key\nstring value")
@dataclass(slots=True, eq=False)
class KeyValue(Message):
    key: str = ""
    value: str = ""


@message(
    "diagnostic_msgs/msg/DiagnosticStatus",
    """
    byte OK=0
    byte WARN=1
    byte ERROR=2
    byte STALE=3
    byte level
    string name
    string message
    string hardware_id
    KeyValue[] values
    """,
)
@dataclass(slots=True, eq=False)
class DiagnosticStatus(Message):
    OK: ClassVar[int] = 0
    WARN: ClassVar[int] = 1
    ERROR: ClassVar[int] = 2
    STALE: ClassVar[int] = 3

    level: int = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: list[KeyValue] = field(default_factory=list)


@message(
    "diagnostic_msgs/msg/DiagnosticArray",
    "std_msgs/Header header\nDiagnosticStatus[] status",
)
@dataclass(slots=True, eq=False)
class DiagnosticArray(Message):
    header: Header = field(default_factory=Header)
    status: list[DiagnosticStatus] = field(default_factory=list)
