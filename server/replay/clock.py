"""The replay clock: position in the flight (log time, epoch ns), play/pause and speed.

Pure arithmetic on a wall clock given by the caller (monotonic seconds), so it is tested without
sleeping. While playing, position = anchor + (wall − wall anchor) × speed, clamped to the flight.
"""

from __future__ import annotations

from server.replay.errors import ReplayError
from shared.timeutil import NS_PER_S

MIN_SPEED = 0.1
MAX_SPEED = 10.0


class ReplayClock:
    """Where a replay is in its flight ``[start_ns, end_ns]`` (log time)."""

    def __init__(self, start_ns: int, end_ns: int) -> None:
        self.start_ns = int(start_ns)
        self.end_ns = max(int(end_ns), self.start_ns)
        self.speed = 1.0
        self.playing = False
        self._anchor_ns = self.start_ns
        self._anchor_wall_s = 0.0

    def clamp(self, t_ns: int) -> int:
        return min(max(int(t_ns), self.start_ns), self.end_ns)

    def position(self, now_s: float) -> int:
        """Log time shown at wall time ``now_s``."""
        if not self.playing:
            return self._anchor_ns
        elapsed_ns = round((now_s - self._anchor_wall_s) * self.speed * NS_PER_S)
        return self.clamp(self._anchor_ns + elapsed_ns)

    def due_wall_s(self, t_ns: int) -> float:
        """Wall time at which ``t_ns`` is due while playing (for the lag of a delivery)."""
        return self._anchor_wall_s + (t_ns - self._anchor_ns) / (self.speed * NS_PER_S)

    def at_end(self, now_s: float) -> bool:
        return self.position(now_s) >= self.end_ns

    def play(self, now_s: float) -> None:
        """Start (from the beginning if at the end)."""
        position = self.position(now_s)
        self._anchor_ns = self.start_ns if position >= self.end_ns else position
        self._anchor_wall_s = now_s
        self.playing = True

    def pause(self, now_s: float) -> None:
        self._anchor_ns = self.position(now_s)
        self._anchor_wall_s = now_s
        self.playing = False

    def seek(self, t_ns: int, now_s: float) -> int:
        """Jump to ``t_ns`` (clamped); playing goes on from there. Returns the new position."""
        self._anchor_ns = self.clamp(t_ns)
        self._anchor_wall_s = now_s
        return self._anchor_ns

    def set_speed(self, speed: float, now_s: float) -> None:
        """0.1× to 10×; :class:`ReplayError` outside."""
        if not MIN_SPEED <= speed <= MAX_SPEED:
            raise ReplayError(f"speed {speed} outside {MIN_SPEED}–{MAX_SPEED}")
        self._anchor_ns = self.position(now_s)
        self._anchor_wall_s = now_s
        self.speed = float(speed)
