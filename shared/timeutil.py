"""Time helpers. Canonical time inside the project is integer nanoseconds since the Unix epoch.

ROS 2 stamps are (sec: int32, nanosec: uint32); `.tum` files and reports use float seconds.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

NS_PER_S = 1_000_000_000


def split_stamp_ns(stamp_ns: int) -> tuple[int, int]:
    """Epoch nanoseconds → ROS 2 ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return sec, nanosec


def join_stamp_ns(sec: int, nanosec: int) -> int:
    """ROS 2 ``(sec, nanosec)`` → epoch nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)


def seconds_from_ns(stamp_ns: int | npt.NDArray[np.int64]) -> float | npt.NDArray[np.float64]:
    """Epoch nanoseconds → float epoch seconds (µs resolution is kept at epoch magnitudes)."""
    if isinstance(stamp_ns, np.ndarray):
        return stamp_ns.astype(np.float64) / NS_PER_S
    return int(stamp_ns) / NS_PER_S


def ns_from_seconds(stamp_s: float) -> int:
    """Float seconds → integer nanoseconds, rounded to the nearest nanosecond."""
    return round(stamp_s * NS_PER_S)
