"""The IMU's raw gyro (``/imu/data`` angular velocity, ``base_link``, rad/s) as a track the
heading blend (:mod:`agent.odometry.heading_blend`) integrates."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class GyroTrack:
    """Body angular rates at strictly increasing epoch-ns stamps, appendable live."""

    def __init__(self) -> None:
        self._t_ns: IntArray = np.empty(0, dtype=np.int64)
        self._rate: FloatArray = np.empty((0, 3))

    def __len__(self) -> int:
        return int(self._t_ns.size)

    def append(self, stamps_ns: npt.ArrayLike, rates_rad_s: npt.ArrayLike) -> None:
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        w = np.asarray(rates_rad_s, dtype=np.float64).reshape(-1, 3)
        keep = np.all(np.isfinite(w), axis=1)
        if self._t_ns.size:
            keep &= t > self._t_ns[-1]
        t, w = t[keep], w[keep]
        if t.size == 0:
            return
        increasing = np.concatenate([[True], np.diff(t) > 0])
        self._t_ns = np.concatenate([self._t_ns, t[increasing]])
        self._rate = np.concatenate([self._rate, w[increasing]])

    @property
    def last_ns(self) -> int:
        return int(self._t_ns[-1])

    def samples(self, t0_ns: int, t1_ns: int, after: bool = False) -> tuple[IntArray, FloatArray]:
        """Stamps and rates from the sample holding at ``t0_ns`` (if any) up to ``t1_ns`` (and
        with ``after`` the first one after it, if any)."""
        lo = max(int(np.searchsorted(self._t_ns, t0_ns, side="right")) - 1, 0)
        hi = int(np.searchsorted(self._t_ns, t1_ns, side="right")) + int(after)
        return self._t_ns[lo:hi], self._rate[lo:hi]

    def drop_before(self, t_ns: int) -> None:
        """Forget samples older than the one holding at ``t_ns`` (bounded memory live)."""
        cut = max(0, int(np.searchsorted(self._t_ns, t_ns, side="right")) - 1)
        self._t_ns, self._rate = self._t_ns[cut:], self._rate[cut:]
