"""A profile as commented YAML: every field preceded by its description, so the file documents
itself (``tam profile init`` writes the defaults this way; a saved profile keeps the comments)."""

from __future__ import annotations

import textwrap
from typing import Any

import yaml
from pydantic import BaseModel

from agent.profile.model import DroneProfile

COMMENT_WIDTH = 96
INDENT = "  "
HEADER = """\
TAM drone profile: everything the onboard agent needs to fly this drone.
  tam profile check FILE      validate it and print what the agent will use
  tam agent --profile FILE    fly with it (command-line device options override devices:)
Lengths in metres, angles as the field names say; frames REP-103 (x forward, y left, z up).
Transforms: xyz_m, then rpy_deg = URDF roll, pitch, yaw about the parent's fixed x, y, z axes."""


def render_profile(profile: DroneProfile) -> str:
    """The profile as YAML with a comment above every field; parses back to ``profile``."""
    lines = [f"# {line}".rstrip() for line in HEADER.splitlines()]
    _fields(profile, 0, lines)
    return "\n".join(lines) + "\n"


def _comment(text: str, depth: int, lines: list[str]) -> None:
    prefix = INDENT * depth + "# "
    lines.extend(textwrap.wrap(text, COMMENT_WIDTH - len(prefix), initial_indent=prefix,
                               subsequent_indent=prefix))  # fmt: skip


def _fields(model: BaseModel, depth: int, lines: list[str]) -> None:
    for name, info in type(model).model_fields.items():
        value = getattr(model, name)
        description = info.description
        if description is None and isinstance(value, BaseModel):
            description = (type(value).__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        if description:
            _comment(description, depth, lines)
        pad = INDENT * depth
        if isinstance(value, BaseModel):
            lines.append(f"{pad}{name}:")
            _fields(value, depth + 1, lines)
        elif isinstance(value, list | dict) and value:
            block = yaml.safe_dump(_plain(value), sort_keys=False, default_flow_style=False)
            lines.append(f"{pad}{name}:")
            lines.extend(f"{pad}{INDENT}{line}" for line in block.splitlines())
        else:
            lines.append(f"{pad}{name}: {_scalar(value)}")


def _plain(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _scalar(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if hasattr(value, "isoformat"):
        return str(value.isoformat())
    text = yaml.safe_dump(value, default_flow_style=True).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()
