"""An applied zero angle is written into the drone's profile, with its history, and the next
start of the agent flies it."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest

from agent.live.calibration import AgentCalibration
from agent.live.commands import CommandError
from agent.live.profile_store import ProfileStore
from agent.profile import DroneProfile, load_profile, save_profile


def _calibration(path: Path) -> tuple[AgentCalibration, ProfileStore]:
    profile = load_profile(path)
    store = ProfileStore(path, profile)
    zero = profile.zero_angle
    return AgentCalibration(profile.drone_id, zero.value_rad, zero.source, store=store), store


def _apply(cal: AgentCalibration, value: float, **extra: object) -> dict[str, object]:
    body = {"zero_angle_rad": value, "method": "motion", "by": "operator@test", **extra}
    reply: dict[str, object] = json.loads(cal.handle_calibration(json.dumps(body).encode()))
    return reply


def test_an_applied_zero_angle_is_in_the_profile_and_survives_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "d1.yaml"
    save_profile(path, DroneProfile(drone_id="d1"))
    cal, store = _calibration(path)
    assert cal.zero_angle_rad == 0.0 and cal.source == "uncalibrated"
    _apply(cal, 0.0401, sigma_rad=0.0007)
    _apply(cal, 0.0398, sigma_rad=0.0004)
    on_disk = load_profile(path)
    assert on_disk == store.profile
    zero = on_disk.zero_angle
    assert (zero.value_rad, zero.sigma_rad, zero.source, zero.by) == (
        0.0398,
        0.0004,
        "motion",
        "operator@test",
    )
    assert [(c.old_value_rad, c.value_rad) for c in zero.history] == [
        (0.0, 0.0401),
        (0.0401, 0.0398),
    ]
    assert zero.date is not None
    again, _ = _calibration(path)
    assert again.zero_angle_rad == 0.0398 and again.source == "motion"
    assert len(again.state.history) == 2


def test_a_profile_that_cannot_be_written_keeps_the_value_in_force(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "d1.yaml"
    save_profile(path, DroneProfile(drone_id="d1"))
    cal, _ = _calibration(path)

    def disk_full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", disk_full)  # a full disk cannot be made here
    with pytest.raises(CommandError, match="cannot persist"):
        _apply(cal, 0.05)
    assert cal.zero_angle_rad == 0.0
    assert load_profile(path).zero_angle.value_rad == 0.0


def test_a_bad_sigma_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "d1.yaml"
    save_profile(path, DroneProfile(drone_id="d1"))
    cal, _ = _calibration(path)
    for sigma in (-1.0, "0.1", float("nan"), 4.0):
        with pytest.raises(CommandError, match="invalid: sigma_rad"):
            _apply(cal, 0.05, sigma_rad=sigma)
    assert load_profile(path).zero_angle.value_rad == 0.0
