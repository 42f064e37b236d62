"""The IMU's raw gyro (``/imu/data`` angular velocity, ``base_link``, rad/s), integrated.

The first sweep has no knot before it, so its correction's rate must come from elsewhere; RO's
heading wanders within that second (the FC's yaw walk), and the mean rate of the sweeps after it
cannot know how (~0.017° RMS at the knot over 13 simulated orbits). The gyro measured it: its
rotation over the first half-sweep, with its bias estimated against the corrected rotation of the
sweeps after it, gives that yaw to ~0.008° (white noise over half a second, and the bias's error
over the bootstrap's few seconds).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

BIAS_ITERATIONS = 3
BIAS_STEP_RAD_S = 1e-5
"""Finite-difference step of the bias estimate's Jacobian."""
MAX_BIAS_RAD_S = float(np.deg2rad(1.0))
"""A larger estimated bias means the gyro and the odometry disagree: not used."""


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

    def covers(self, t0_ns: int, t1_ns: int, max_gap_ns: int = 50_000_000) -> bool:
        """Samples from before ``t0_ns`` to after ``t1_ns``, none further apart than
        ``max_gap_ns`` in between."""
        t = self._t_ns
        if t.size < 2 or t[0] > t0_ns or t[-1] < t1_ns:
            return False
        lo = max(int(np.searchsorted(t, t0_ns, side="right")) - 1, 0)
        hi = int(np.searchsorted(t, t1_ns, side="left"))
        return bool(np.all(np.diff(t[lo : hi + 1]) <= max_gap_ns))

    def rotation(self, t0_ns: int, t1_ns: int, bias_rad_s: FloatArray | None = None) -> FloatArray:
        """The body's rotation from ``t0_ns`` to ``t1_ns`` (``R(t0)ᵀ·R(t1)``), each sample's rate
        held until the next, less ``bias_rad_s``."""
        t = self._t_ns
        inside = t[(t > t0_ns) & (t < t1_ns)]
        edges = np.concatenate([[t0_ns], inside, [t1_ns]]).astype(np.int64)
        held = np.clip(np.searchsorted(t, edges[:-1], side="right") - 1, 0, t.size - 1)
        rates = self._rate[held] - (0.0 if bias_rad_s is None else bias_rad_s)
        steps = Rotation.from_rotvec(rates * (np.diff(edges) * 1e-9)[:, None]).as_matrix()
        R = np.eye(3)
        for step in steps:
            R = R @ step
        return R

    def bias(self, R_a: FloatArray, R_b: FloatArray, t_a_ns: int, t_b_ns: int) -> FloatArray | None:
        """The gyro bias (rad/s, body) that makes the integrated rotation from ``t_a_ns`` to
        ``t_b_ns`` equal ``R_aᵀ·R_b`` (orientations known there, e.g. corrected ones); None if
        implausible."""
        target = R_a.T @ R_b
        bias = np.zeros(3)

        def residual(b: FloatArray) -> FloatArray:
            R = self.rotation(t_a_ns, t_b_ns, b)
            return np.asarray(Rotation.from_matrix(R.T @ target).as_rotvec())

        for _ in range(BIAS_ITERATIONS):
            r0 = residual(bias)
            J = np.empty((3, 3))
            for k in range(3):
                step = np.zeros(3)
                step[k] = BIAS_STEP_RAD_S
                J[:, k] = (residual(bias + step) - r0) / BIAS_STEP_RAD_S
            bias = bias - np.linalg.lstsq(J, r0, rcond=None)[0]
        if not np.all(np.isfinite(bias)) or np.linalg.norm(bias) > MAX_BIAS_RAD_S:
            return None
        return bias
