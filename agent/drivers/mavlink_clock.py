"""The flight controller's clock → the host's epoch clock, one mapping per FC time base.

MAVLink stamps are either time since the FC booted (``time_boot_ms``; ``time_usec`` on most
autopilots) or Unix epoch time (``time_usec`` on some, and on our emulator's ODOMETRY). The
MAVLink spec lets a receiver tell them apart by magnitude, and so does :class:`FcClocks`: each
base gets its own :class:`FcClock`, so an FC that mixes them (epoch ODOMETRY, boot-time IMU)
never resets one mapping with the other's offset.
"""

from __future__ import annotations

CLOCK_DRIFT_MAX = 1e-4
"""How fast (ns per ns of host time) the host−FC offset may grow: 100 ppm, two ±50 ppm crystal
oscillators (the FC's and the host's) drifting apart, the worst the tolerance of a typical
quartz allows."""
CLOCK_RESET_NS = 1_000_000_000
"""A delay this far (1 s) from the tracked offset is a new clock (an FC reboot), not latency."""
EPOCH_TIME_BASE_MIN_NS = 1_262_304_000 * 10**9
"""FC stamps at or above 2010-01-01 (epoch ns) are epoch time: a boot clock would need 40 years
of uptime to get there."""


class FcClock:
    """Maps FC timestamps (ns, one epoch) to host epoch ns by the minimum observed delay.

    The smallest ``received − fc`` seen is the transport's fixed latency plus the clocks'
    offset; the mapping keeps it, lets it creep up at :data:`CLOCK_DRIFT_MAX` (so a slowly
    drifting FC clock is followed) and starts over when a delay jumps by :data:`CLOCK_RESET_NS`.
    """

    def __init__(self) -> None:
        self._offset_ns: int | None = None
        self._received_ns = 0

    def host_ns(self, fc_ns: int, received_ns: int) -> int:
        """Host epoch ns of an FC stamp ``fc_ns`` received at host time ``received_ns``."""
        delay = received_ns - fc_ns
        offset = self._offset_ns
        if offset is None or abs(delay - offset) > CLOCK_RESET_NS:
            offset = delay
        else:
            creep = round(max(received_ns - self._received_ns, 0) * CLOCK_DRIFT_MAX)
            offset = min(delay, offset + creep)
        self._offset_ns, self._received_ns = offset, received_ns
        return fc_ns + offset


class FcClocks:
    """One :class:`FcClock` for the FC's boot time and one for its epoch time."""

    def __init__(self) -> None:
        self._boot, self._epoch = FcClock(), FcClock()

    def host_ns(self, fc_ns: int, received_ns: int) -> int:
        """Host epoch ns of an FC stamp in either base (told apart by magnitude)."""
        clock = self._epoch if fc_ns >= EPOCH_TIME_BASE_MIN_NS else self._boot
        return clock.host_ns(fc_ns, received_ns)
