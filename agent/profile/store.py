"""Reading, writing and recording drone profiles.

A profile travels as its rendered YAML text (:func:`agent.profile.render.render_profile`) and
the SHA-256 of that text: ``sha256sum`` of a downloaded ``profile.yaml`` equals the recorded
hash. Logs carry it as the MCAP metadata record ``profile`` = ``{"yaml", "hash"}``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import yaml
from pydantic import ValidationError

from agent.profile.errors import ProfileError
from agent.profile.model import DroneProfile
from agent.profile.render import render_profile

PROFILE_METADATA = "profile"
"""Name of the MCAP metadata record holding the profile in force (keys ``yaml``, ``hash``)."""


def parse_profile(text: str, where: str = "profile") -> DroneProfile:
    """A profile from YAML text; :class:`ProfileError` names the first bad field."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" (line {mark.line + 1})" if mark is not None else ""
        raise ProfileError(f"{where}: not YAML{line}: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise ProfileError(f"{where}: expected a YAML mapping of profile fields")
    try:
        return DroneProfile.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = ".".join(str(p) for p in first["loc"]) or "(top level)"
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        message = str(first["msg"]).removeprefix("Value error, ")
        raise ProfileError(f"{where}: {field}: {message}{more}") from None


def load_profile(path: Path) -> DroneProfile:
    """Read and validate the profile at ``path``."""
    try:
        text = path.expanduser().read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(
            f"no drone profile at {path} (create one: tam profile init {path})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"cannot read profile {path}: {exc}") from None
    return parse_profile(text, str(path))


def profile_hash(text: str) -> str:
    """SHA-256 (hex) of a profile's text."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def save_profile(path: Path, profile: DroneProfile) -> str:
    """Write ``profile`` atomically (temporary file beside it, fsync, rename); its hash."""
    text = render_profile(profile)
    target = path.expanduser()
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise ProfileError(f"cannot write profile {path}: {exc}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise ProfileError(f"cannot write profile {path}: {exc}") from None
    return profile_hash(text)


def profile_record(profile: DroneProfile) -> dict[str, str]:
    """The ``profile`` metadata record: the rendered YAML and its hash."""
    text = render_profile(profile)
    return {"yaml": text, "hash": profile_hash(text)}


def profile_from_record(record: Mapping[str, str], where: str = "log") -> DroneProfile:
    """The profile of a ``profile`` metadata record (its hash checked)."""
    text = record.get("yaml")
    if not isinstance(text, str):
        raise ProfileError(f"{where}: the profile record has no yaml")
    recorded = record.get("hash")
    if recorded is not None and recorded != profile_hash(text):
        raise ProfileError(f"{where}: the profile record's hash does not match its text")
    return parse_profile(text, f"{where} profile")
