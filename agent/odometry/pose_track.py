"""A time series of poses with fast vectorised interpolation (lerp + slerp), appendable live."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from shared import se3

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def _slerp(q0: FloatArray, q1: FloatArray, alpha: FloatArray) -> FloatArray:
    """Row-wise slerp of xyzw quaternions ``(M, 4)``, shorter arc."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * theta) / safe)
    w1 = np.where(small, alpha, np.sin(alpha * theta) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))


class PoseTrack:
    """Poses ``T_odom_base`` at strictly increasing epoch-ns stamps; queries clamp at the ends."""

    def __init__(self) -> None:
        self._t_ns: IntArray = np.empty(0, dtype=np.int64)
        self._xyz: FloatArray = np.empty((0, 3))
        self._q_xyzw: FloatArray = np.empty((0, 4))

    def __len__(self) -> int:
        return int(self._t_ns.size)

    @property
    def stamps_ns(self) -> IntArray:
        return self._t_ns

    @property
    def first_ns(self) -> int:
        return int(self._t_ns[0])

    @property
    def last_ns(self) -> int:
        return int(self._t_ns[-1])

    def append(self, stamps_ns: npt.ArrayLike, T: npt.ArrayLike) -> None:
        t = np.atleast_1d(np.asarray(stamps_ns, dtype=np.int64))
        T_arr = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
        if self._t_ns.size:
            keep = t > self._t_ns[-1]
            t, T_arr = t[keep], T_arr[keep]
        order_ok = np.concatenate([[True], np.diff(t) > 0])
        t, T_arr = t[order_ok], T_arr[order_ok]
        if t.size == 0:
            return
        q = Rotation.from_matrix(T_arr[:, :3, :3]).as_quat()
        self._t_ns = np.concatenate([self._t_ns, t])
        self._xyz = np.concatenate([self._xyz, T_arr[:, :3, 3]])
        self._q_xyzw = np.concatenate([self._q_xyzw, q])

    def drop_before(self, t_ns: int) -> None:
        """Forget samples older than the one bracketing ``t_ns`` (bounded memory live)."""
        cut = max(0, int(np.searchsorted(self._t_ns, t_ns)) - 1)
        self._t_ns, self._xyz, self._q_xyzw = self._t_ns[cut:], self._xyz[cut:], self._q_xyzw[cut:]

    def at(self, query_ns: npt.ArrayLike) -> FloatArray:
        """Poses ``(M, 4, 4)`` at ``query_ns`` (clamped to the covered span)."""
        query = np.atleast_1d(np.asarray(query_ns, dtype=np.float64))
        t = self._t_ns
        if t.size == 1:
            T0 = se3.from_translation_quaternion(self._xyz[0], self._q_xyzw[0])
            return np.broadcast_to(T0, (query.size, 4, 4)).copy()
        rel = (t - t[0]).astype(np.float64)
        qrel = np.clip(query - float(t[0]), 0.0, rel[-1])
        hi = np.clip(np.searchsorted(rel, qrel, side="right"), 1, t.size - 1)
        lo = hi - 1
        alpha = (qrel - rel[lo]) / (rel[hi] - rel[lo])
        xyz = self._xyz[lo] + alpha[:, None] * (self._xyz[hi] - self._xyz[lo])
        q = _slerp(self._q_xyzw[lo], self._q_xyzw[hi], alpha)
        return se3.from_translation_quaternion(xyz, q)
