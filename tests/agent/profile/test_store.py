"""Profiles on disk and in logs: atomic writes, the recorded hash, clear errors."""

from __future__ import annotations

import errno
import hashlib
import os
from pathlib import Path

import pytest

from agent.profile import (
    DroneProfile,
    ProfileError,
    load_profile,
    profile_from_record,
    profile_record,
    save_profile,
)


def test_save_then_load_and_the_hash_is_the_files_sha256(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "d1.yaml"
    profile = DroneProfile(drone_id="d1")
    digest = save_profile(path, profile)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest()
    assert load_profile(path) == profile
    assert profile_record(profile)["hash"] == digest
    assert [p.name for p in path.parent.iterdir()] == ["d1.yaml"]  # no temporary left behind


def test_a_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "d1.yaml"
    save_profile(path, DroneProfile(drone_id="d1"))
    before = path.read_bytes()

    def disk_full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", disk_full)  # a full disk cannot be made here
    with pytest.raises(ProfileError, match="No space left"):
        save_profile(path, DroneProfile(drone_id="d2"))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["d1.yaml"]


def test_a_missing_profile_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="tam profile init"):
        load_profile(tmp_path / "nope.yaml")


def test_a_record_whose_text_was_altered_is_refused() -> None:
    record = profile_record(DroneProfile(drone_id="d1"))
    assert profile_from_record(record) == DroneProfile(drone_id="d1")
    tampered = {**record, "yaml": record["yaml"].replace("d1", "d2")}
    with pytest.raises(ProfileError, match="hash"):
        profile_from_record(tampered)
