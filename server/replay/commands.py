"""Commands a page sends over ``WS /ws/replay/<session>`` (JSON objects), checked.

``{"cmd": "play"}`` · ``{"cmd": "pause"}`` · ``{"cmd": "seek", "t": epoch_s}`` or
``{"cmd": "seek", "offset_s": s_from_start}`` · ``{"cmd": "speed", "value": 0.1…10}`` ·
``{"cmd": "step", "direction": 1 | -1, "what": "pose" | "sweep"}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from server.replay.errors import ReplayError
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_TAM_POSE, TOPIC_TAM_SWEEP

STEP_TOPICS = {"pose": TOPIC_TAM_POSE, "sweep": TOPIC_TAM_SWEEP}
MAX_OFFSET_S = 1e7
"""Far beyond any flight; bigger offsets are refused rather than overflowing."""


@dataclass(frozen=True, slots=True)
class Command:
    kind: str
    t_ns: int | None = None
    offset_ns: int | None = None
    speed: float | None = None
    direction: int = 0
    topic: str = TOPIC_TAM_POSE


def _number(raw: dict[str, Any], key: str) -> float:
    value = raw.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ReplayError(f"{raw.get('cmd')}: {key} must be a finite number")
    return float(value)


def parse_command(raw: object) -> Command:
    """A :class:`Command`, or :class:`ReplayError` saying what is wrong."""
    if not isinstance(raw, dict):
        raise ReplayError("a command is a JSON object with a 'cmd'")
    kind = raw.get("cmd")
    if kind in ("play", "pause"):
        return Command(str(kind))
    if kind == "seek":
        if "offset_s" in raw:
            offset_s = _number(raw, "offset_s")
            if abs(offset_s) > MAX_OFFSET_S:
                raise ReplayError("seek: offset_s out of range")
            return Command("seek", offset_ns=round(offset_s * NS_PER_S))
        t_s = _number(raw, "t")
        if not 0 <= t_s < 2**63 / NS_PER_S:
            raise ReplayError("seek: t out of range")
        return Command("seek", t_ns=round(t_s * NS_PER_S))
    if kind == "speed":
        return Command("speed", speed=_number(raw, "value"))
    if kind == "step":
        direction = raw.get("direction")
        what = raw.get("what", "pose")
        if direction not in (1, -1) or what not in STEP_TOPICS:
            raise ReplayError("step: direction is 1 or -1, what is 'pose' or 'sweep'")
        return Command("step", direction=int(direction), topic=STEP_TOPICS[str(what)])
    raise ReplayError(f"unknown command {kind!r} (play, pause, seek, speed, step)")
