"""The replay clock (play, pause, speed 0.1×–10×, seek, end) and the page's commands."""

from __future__ import annotations

import pytest

from server.replay.clock import ReplayClock
from server.replay.commands import parse_command
from server.replay.errors import ReplayError
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_TAM_SWEEP

START = 1_000 * NS_PER_S
END = START + 60 * NS_PER_S


def test_playing_advances_at_speed_and_stops_at_the_end() -> None:
    clock = ReplayClock(START, END)
    assert clock.position(5.0) == START and not clock.playing
    clock.play(10.0)
    assert clock.position(12.0) == START + 2 * NS_PER_S
    clock.set_speed(10.0, 12.0)
    assert clock.position(13.0) == START + 12 * NS_PER_S
    clock.pause(13.0)
    assert clock.position(100.0) == START + 12 * NS_PER_S
    clock.play(100.0)
    assert clock.position(200.0) == END and clock.at_end(200.0)
    clock.pause(200.0)
    clock.play(201.0)  # from the end: starts over
    assert clock.position(201.0) == START


def test_seek_clamps_and_speed_is_bounded() -> None:
    clock = ReplayClock(START, END)
    assert clock.seek(START - NS_PER_S, 0.0) == START
    assert clock.seek(END + NS_PER_S, 0.0) == END
    clock.seek(START + 30 * NS_PER_S, 1.0)
    clock.set_speed(0.1, 1.0)
    clock.play(1.0)
    assert clock.position(11.0) == START + 31 * NS_PER_S
    for bad in (0.05, 10.5):
        with pytest.raises(ReplayError, match="speed"):
            clock.set_speed(bad, 2.0)


def test_commands_parse_and_bad_ones_say_why() -> None:
    assert parse_command({"cmd": "play"}).kind == "play"
    assert parse_command({"cmd": "seek", "offset_s": 2.5}).offset_ns == 2_500_000_000
    assert parse_command({"cmd": "seek", "t": 1000.5}).t_ns == 1_000_500_000_000
    assert parse_command({"cmd": "speed", "value": 4}).speed == 4.0
    step = parse_command({"cmd": "step", "direction": -1, "what": "sweep"})
    assert step.direction == -1 and step.topic == TOPIC_TAM_SWEEP
    for bad, why in (
        ([1], "JSON object"),
        ({"cmd": "fly"}, "unknown command"),
        ({"cmd": "seek", "t": "soon"}, "finite number"),
        ({"cmd": "seek", "t": float("nan")}, "finite number"),
        ({"cmd": "seek", "offset_s": 1e30}, "out of range"),
        ({"cmd": "speed", "value": True}, "finite number"),
        ({"cmd": "step", "direction": 2}, "direction"),
    ):
        with pytest.raises(ReplayError, match=why):
            parse_command(bad)
