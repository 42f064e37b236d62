"""Servo encoder track: unwraps the raw encoder angle and gives θ at any beam time.

θ is read from a straight line fitted to the readings within ``smoothing_s`` either side of the
beam's time, not interpolated between the two nearest: the MX-28 reports whole ticks (0.088°),
and each reading's rounding, carried into the scan lines near it, turns every sweep by a few
hundredths of a degree about the spin axis, which is yaw. On the simulator that was most of the
odometry's heading error (the frame error the tags carry). The servo spins at a near-constant
rate, so a line over ±0.25 s (~75 readings) averages the rounding out and bends with the speed's
slow ripple by well under 0.01°.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TWO_PI = 2.0 * np.pi
ENCODER_SMOOTHING_S = 0.25
"""Default half window of the line θ is read from (0: interpolate between readings)."""
MIN_FIT_READINGS = 3


class EncoderTrack:
    """Unwrapped servo angle over time. Raw positions may wrap at 2π or count turns (DESIGN §4).

    Samples are appended in time order; θ = unwrapped encoder angle + zero angle, read from a line
    fitted over ``smoothing_s`` either side (see the module docstring).
    """

    def __init__(
        self,
        zero_angle_rad: float = 0.0,
        keep_s: float = 10.0,
        smoothing_s: float = ENCODER_SMOOTHING_S,
    ) -> None:
        if smoothing_s < 0:
            raise ValueError(f"smoothing_s must be non-negative, got {smoothing_s}")
        self.zero_angle_rad = zero_angle_rad
        self.smoothing_ns = round(smoothing_s * 1e9)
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

    def settled(self, t_ns: int) -> bool:
        """Readings reach a smoothing window past ``t_ns``: θ there will not change any more
        (live and offline read the same θ)."""
        latest = self.latest_ns
        return latest is not None and latest >= t_ns + self.smoothing_ns

    def theta_rad(self, t_ns: npt.ArrayLike) -> FloatArray:
        """θ (laser rotation about the mount x axis) at ``t_ns``: the local line fit (or, where
        fewer than three readings are in the window, linear interpolation)."""
        t = np.asarray(t_ns, dtype=np.int64)
        theta = self._interpolated(t)
        if self.smoothing_ns > 0 and t.size and self._t_ns.size >= MIN_FIT_READINGS:
            theta = self._line_fit(t, theta)
        return theta + self.zero_angle_rad

    def _interpolated(self, t: IntArray) -> FloatArray:
        ref = self._t_ns[0]
        return np.interp(
            (t - ref).astype(np.float64), (self._t_ns - ref).astype(np.float64), self._angle_rad
        )

    def _line_fit(self, t: IntArray, fallback: FloatArray) -> FloatArray:
        """Least-squares line through the readings within ±``smoothing_ns`` of each time, from
        prefix sums over the readings the query spans (relative to the first: well conditioned)."""
        w = self.smoothing_ns
        lo = int(np.searchsorted(self._t_ns, t.min() - w))
        hi = int(np.searchsorted(self._t_ns, t.max() + w, side="right"))
        ts = (self._t_ns[lo:hi] - self._t_ns[lo]).astype(np.float64) * 1e-9
        a = self._angle_rad[lo:hi] - self._angle_rad[lo]
        sums = np.zeros((5, ts.size + 1))
        np.cumsum(np.stack([np.ones_like(ts), ts, a, ts * ts, ts * a]), axis=1, out=sums[:, 1:])
        tq = ((t - self._t_ns[lo]).astype(np.float64) * 1e-9).reshape(-1)
        half = w * 1e-9
        i0 = np.searchsorted(ts, tq - half)
        i1 = np.searchsorted(ts, tq + half, side="right")
        n, s_t, s_a, s_tt, s_ta = sums[:, i1] - sums[:, i0]
        enough = n >= MIN_FIT_READINGS
        n = np.maximum(n, 1.0)
        mean_t, mean_a = s_t / n, s_a / n
        var_t = s_tt / n - mean_t**2
        enough &= var_t > 0
        slope = (s_ta / n - mean_t * mean_a) / np.where(enough, var_t, 1.0)
        fitted = mean_a + slope * (tq - mean_t) + self._angle_rad[lo]
        return np.where(enough, fitted, fallback.reshape(-1)).reshape(fallback.shape)
