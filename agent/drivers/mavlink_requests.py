"""Asking the flight controller for messages at a rate (MAV_CMD_SET_MESSAGE_INTERVAL).

MAVLink's command protocol answers a COMMAND_LONG with a COMMAND_ACK that names the command but
not its parameters, so two SET_MESSAGE_INTERVAL in flight could not be told apart:
:class:`MessageIntervalRequests` keeps one in flight, attributes each ACK to it, and moves on
after :data:`ACK_TIMEOUT_S` without one. Requests go out in rounds at most every
:data:`REQUEST_PERIOD_S`: the first asks for every message; later ones only while the caller
says the stream does not flow (an FC reboot forgets the rates), or for messages never answered.
No I/O: the driver sends what :meth:`~MessageIntervalRequests.next_command` returns.
"""

from __future__ import annotations

from collections.abc import Iterable

from pymavlink.dialects.v20 import common as mavlink

REQUEST_PERIOD_S = 2.0
"""Rounds start at most this often: an FC answers in milliseconds and starts the stream on its
next scheduler tick, so a round still without data after 2 s has failed, while asking more
often only floods a link that is already down."""
ACK_TIMEOUT_S = 0.5
"""A COMMAND_ACK comes back within tens of milliseconds over the links a companion computer
uses (UART at 921600 baud, USB, UDP through mavlink-router); 0.5 s without one is a lost
command or an FC that ignores it."""
NS_PER_S = 1_000_000_000
MAX_CONFIRMATION = 255
"""COMMAND_LONG.confirmation is a uint8 (0 = first transmission, counted up on resends)."""

_PENDING_RESULTS = (mavlink.MAV_RESULT_IN_PROGRESS,)


def result_name(result: int | None) -> str:
    """``MAV_RESULT_UNSUPPORTED`` → ``unsupported``; ``None`` (no ACK in time) → ``no_answer``."""
    if result is None:
        return "no_answer"
    entry = mavlink.enums["MAV_RESULT"].get(result)
    if entry is None:
        return f"result_{result}"
    return entry.name.removeprefix("MAV_RESULT_").lower()


def refused(result: int | None) -> bool:
    """An answer that says no (anything but ACCEPTED or IN_PROGRESS); no answer is not a no."""
    return result is not None and result not in (mavlink.MAV_RESULT_ACCEPTED, *_PENDING_RESULTS)


def message_name(message_id: int) -> str:
    cls = mavlink.mavlink_map.get(message_id)
    return cls.msgname if cls is not None else f"MESSAGE_{message_id}"


class MessageIntervalRequests:
    """SET_MESSAGE_INTERVAL for ``message_ids`` at ``interval_us``, one command in flight."""

    def __init__(self, message_ids: Iterable[int], interval_us: int) -> None:
        self.interval_us = interval_us
        self._ids = list(message_ids)
        self._queue: list[int] = []
        self._in_flight: tuple[int, int] | None = None  # (message id, sent at host ns)
        self._next_round_ns: int | None = None
        self._sent: dict[int, int] = {}
        self.results: dict[int, int | None] = {}
        """Latest answer per message id asked for: a MAV_RESULT, or None for no answer."""
        self.changed = False
        """Set whenever :attr:`results` changes (the caller clears it once it has read them)."""

    def add(self, message_id: int) -> None:
        """Ask for one more message (a fallback), in the round under way or the next one."""
        if message_id not in self._ids:
            self._ids.append(message_id)
            self._queue.append(message_id)

    def reset(self) -> None:
        """A new link (TCP reconnect): forget the command in flight and start a round now."""
        self._queue, self._in_flight, self._next_round_ns = [], None, None

    def next_command(self, now_ns: int, flowing: bool) -> tuple[int, int] | None:
        """``(message id, confirmation)`` to send now, or ``None``.

        ``flowing``: the stream these requests are for is arriving, so only messages that were
        never answered are asked for again.
        """
        if self._in_flight is not None:
            message_id, sent_ns = self._in_flight
            if now_ns - sent_ns < ACK_TIMEOUT_S * NS_PER_S:
                return None
            self._record(message_id, None)
        if not self._queue:
            if self._next_round_ns is not None and now_ns < self._next_round_ns:
                return None
            first_round = self._next_round_ns is None
            wanted = [
                i
                for i in self._ids
                if first_round or not flowing or i not in self.results or self.results[i] is None
            ]
            if not wanted:
                return None
            self._queue = wanted
            self._next_round_ns = now_ns + round(REQUEST_PERIOD_S * NS_PER_S)
        message_id = self._queue.pop(0)
        confirmation = min(self._sent.get(message_id, 0), MAX_CONFIRMATION)
        self._sent[message_id] = self._sent.get(message_id, 0) + 1
        self._in_flight = (message_id, now_ns)
        return message_id, confirmation

    def on_ack(self, result: int, now_ns: int) -> int | None:
        """Attribute a COMMAND_ACK of SET_MESSAGE_INTERVAL; the message id it answered."""
        if self._in_flight is None:
            return None  # late, after its timeout: the next round asks again
        message_id, _ = self._in_flight
        if result in _PENDING_RESULTS:
            self._in_flight = (message_id, now_ns)  # still working: wait a timeout more
            return None
        self._in_flight = None
        self._record(message_id, result)
        return message_id

    def _record(self, message_id: int, result: int | None) -> None:
        self._in_flight = None
        if self.results.get(message_id, -1) != result:
            self.changed = True
        self.results[message_id] = result
