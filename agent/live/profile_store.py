"""The drone's profile file as the home of its zero angle: an applied calibration rewrites the
profile (atomically, the earlier value appended to ``zero_angle.history``), so the next flight,
``tam process`` and the ground station all see the value the pilot applied."""

from __future__ import annotations

import datetime as dt
import threading
from pathlib import Path

from agent.live.calibration import CalibrationState, Change
from agent.profile import DroneProfile, ZeroAngle, save_profile
from agent.profile.model import HISTORY_LIMIT, ZeroAngleChange


def _epoch_s(date: dt.datetime | None) -> float | None:
    if date is None:
        return None
    return (date if date.tzinfo else date.replace(tzinfo=dt.UTC)).timestamp()


def _date(epoch_s: float) -> dt.datetime:
    return dt.datetime.fromtimestamp(epoch_s, tz=dt.UTC)


class ProfileStore:
    """The profile at ``path`` (already loaded as ``profile``); thread-safe."""

    def __init__(self, path: Path, profile: DroneProfile) -> None:
        self.path = path
        self._profile = profile
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"profile {self.path}"

    @property
    def profile(self) -> DroneProfile:
        """The profile in force (with the latest applied zero angle)."""
        with self._lock:
            return self._profile

    def load(self) -> CalibrationState:
        zero = self.profile.zero_angle
        history = [
            Change(c.old_value_rad, c.value_rad, c.source, c.by, _epoch_s(c.date) or 0.0)
            for c in zero.history
        ]
        return CalibrationState(zero.value_rad, zero.source, _epoch_s(zero.date), history)

    def save(self, state: CalibrationState, sigma_rad: float | None) -> None:
        """The profile with ``state``'s latest change as its zero angle, written atomically."""
        if not state.history:
            return
        last = state.history[-1]
        with self._lock:
            old = self._profile.zero_angle
            entry = ZeroAngleChange(
                old_value_rad=last.old_zero_angle_rad,
                value_rad=last.zero_angle_rad,
                sigma_rad=sigma_rad,
                source=last.method,
                by=last.by,
                date=_date(last.changed_at),
            )
            zero = ZeroAngle(
                value_rad=last.zero_angle_rad,
                sigma_rad=sigma_rad,
                source=last.method,
                date=entry.date,
                by=last.by,
                history=[*old.history, entry][-HISTORY_LIMIT:],
            )
            updated = self._profile.model_copy(update={"zero_angle": zero})
            save_profile(self.path, updated)
            self._profile = updated
