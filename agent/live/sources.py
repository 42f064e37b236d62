"""Sensor sources of the live agent: the device drivers (:mod:`agent.live.driver_source`) or the
real-time simulator (:mod:`agent.live.sim_source`).

A source is an iterator of ``(topic, message)`` pairs (raw-log topics and ROS messages of DESIGN
§4) in arrival order, that ends when :meth:`SensorSource.close` is called (from any thread) or
the data runs out. The first message should be ``/tf_static`` (``base_link`` → ``laser_mount``).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Protocol

from agent.profile import DroneProfile
from shared import msgs

SensorMessage = tuple[str, msgs.Message]


class SensorSource(Protocol):
    """What the live agent reads its sensors from (simulator or drivers)."""

    profile: DroneProfile
    """The drone's profile: its mount (the first ``/tf_static``), zero angle, sensor figures."""

    def __iter__(self) -> Iterator[SensorMessage]: ...

    def close(self) -> None:
        """End the iteration (callable from another thread); idempotent."""

    def error_counts(self) -> Mapping[str, int]:
        """Driver error counters, e.g. ``{"laser_corrupt": 0, "laser_dropped": 0}``."""

    def driver_states(self) -> Mapping[str, str]:
        """Each driver's state by sensor (``laser``, ``servo``, ``fc``), e.g. ``"streaming"``,
        ``"unplugged"``; empty for sources without drivers."""
