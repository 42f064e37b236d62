"""Servo encoder track: unwraps the raw encoder angle and gives θ at any beam time."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TWO_PI = 2.0 * np.pi


class EncoderTrack:
    """Unwrapped servo angle over time. Raw positions may wrap at 2π or count turns (DESIGN §4).

    Samples are appended in time order; θ = unwrapped encoder angle + zero angle.
    """

    def __init__(self, zero_angle_rad: float = 0.0, keep_s: float = 10.0) -> None:
        self.zero_angle_rad = zero_angle_rad
        self._keep_ns = int(keep_s * 1e9)
        self._t_ns: IntArray = np.empty(0, dtype=np.int64)
        self._angle_rad: FloatArray = np.empty(0)
        self._last_raw: float | None = None

    def append(self, stamps_ns: npt.ArrayLike, raw_positions_rad: npt.ArrayLike) -> None:
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        raw = np.atleast_1d(np.asarray(raw_positions_rad, dtype=np.float64))
        if t.size == 0:
            return
        if self._last_raw is None:
            steps = np.diff(raw, prepend=raw[0])
            base = raw[0]
        else:
            steps = np.diff(raw, prepend=self._last_raw)
            base = self._angle_rad[-1] if self._angle_rad.size else self._last_raw
        steps = (steps + np.pi) % TWO_PI - np.pi  # wrap at 2π → shortest step
        unwrapped = base + np.cumsum(steps)
        self._last_raw = float(raw[-1])
        keep = t > (self._t_ns[-1] if self._t_ns.size else np.iinfo(np.int64).min)
        self._t_ns = np.concatenate([self._t_ns, t[keep]])
        self._angle_rad = np.concatenate([self._angle_rad, unwrapped[keep]])
        if self._keep_ns > 0 and self._t_ns[-1] - self._t_ns[0] > 2 * self._keep_ns:
            cut = np.searchsorted(self._t_ns, self._t_ns[-1] - self._keep_ns)
            self._t_ns, self._angle_rad = self._t_ns[cut:], self._angle_rad[cut:]

    @property
    def latest_ns(self) -> int | None:
        return int(self._t_ns[-1]) if self._t_ns.size else None

    def covers(self, t_ns: int) -> bool:
        return bool(self._t_ns.size >= 2 and self._t_ns[0] <= t_ns <= self._t_ns[-1])

    def theta_rad(self, t_ns: npt.ArrayLike) -> FloatArray:
        """θ (laser rotation about the mount x axis) at ``t_ns``, linearly interpolated."""
        t = np.asarray(t_ns, dtype=np.float64)
        ref = float(self._t_ns[0])
        return (
            np.interp(t - ref, (self._t_ns - self._t_ns[0]).astype(np.float64), self._angle_rad)
            + self.zero_angle_rad
        )
