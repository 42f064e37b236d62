"""Every readable message of one topic of a recorded flight, parsed, unreadable ones skipped."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from agent.rawlog import RawLogReader
from shared import msgs

T = TypeVar("T")


def readable_messages(reader: RawLogReader, topic: str, parse: Callable[[bytes], T]) -> list[T]:
    """``parse`` of each ``topic`` payload in file order (receive order for a recorded flight,
    3× faster than sorting by log time); a payload ``parse`` rejects (``MessageError``,
    ``ValueError``) is skipped."""
    if topic not in reader.topics():
        return []
    parsed = []
    for message in reader.raw_messages([topic], log_time_order=False):
        try:
            parsed.append(parse(message.data))
        except (msgs.MessageError, ValueError):
            continue
    return parsed
