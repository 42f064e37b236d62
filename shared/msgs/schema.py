"""ros2msg schema texts: the definition followed by every definition it depends on.

The format is the one rosbag2 writes into MCAP and ``mcap_ros2`` parses: the main definition,
then for each dependency a line of 80 ``=``, a line ``MSG: pkg/Name`` and its definition.
"""

from __future__ import annotations

from functools import cache

from shared.msgs.spec import MessageSpec, spec_of

SCHEMA_SEPARATOR = "=" * 80


def _dependencies(spec: MessageSpec, seen: dict[str, MessageSpec]) -> None:
    """Collect nested types depth first, each once, in order of first use."""
    for field in spec.fields:
        if field.is_message and field.base not in seen:
            nested = spec_of(field.base)
            seen[field.base] = nested
            _dependencies(nested, seen)


@cache
def _schema_text(full_name: str) -> str:
    spec = spec_of(full_name)
    seen: dict[str, MessageSpec] = {}
    _dependencies(spec, seen)
    sections = [spec.text]
    for nested in seen.values():
        sections.append(f"{SCHEMA_SEPARATOR}\nMSG: {nested.short_name}\n{nested.text}")
    return "\n".join(sections) + "\n"


def schema_text(type_name: str | type) -> str:
    """Full ros2msg schema text of a type (``sensor_msgs/msg/LaserScan`` or its class)."""
    return _schema_text(spec_of(type_name).full_name)


def type_name(msg_or_cls: object) -> str:
    """``"sensor_msgs/msg/LaserScan"`` for a message, its class, or any accepted name form."""
    return spec_of(msg_or_cls).full_name
