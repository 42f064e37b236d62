"""The background producer behind ``tam process``'s registration thread."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from agent.offline.background import ahead


def test_items_come_in_order_and_all_of_them() -> None:
    assert list(ahead(iter(range(100)), depth=3)) == list(range(100))


def test_producer_runs_ahead_on_its_own_thread() -> None:
    threads: list[str] = []

    def produce() -> Iterator[int]:
        for i in range(3):
            threads.append(threading.current_thread().name)
            yield i

    assert list(ahead(produce())) == [0, 1, 2]
    assert threads == ["ahead"] * 3


def test_a_producer_error_reaches_the_consumer_after_the_good_items() -> None:
    def produce() -> Iterator[int]:
        yield 1
        yield 2
        raise ValueError("scan 3 is corrupt")

    got: list[int] = []
    with pytest.raises(ValueError, match="scan 3 is corrupt"):
        for item in ahead(produce()):
            got.append(item)
    assert got == [1, 2]


def test_closing_early_stops_the_producer() -> None:
    produced: list[int] = []

    def produce() -> Iterator[int]:
        for i in range(10_000):
            produced.append(i)
            yield i

    stream = ahead(produce(), depth=2)
    assert next(stream) == 0
    stream.close()
    time.sleep(0.3)  # longer than the producer's poll: it has seen the stop by now
    count = len(produced)
    time.sleep(0.3)
    assert len(produced) == count < 10  # stopped, and never ran far ahead
    assert not any(t.name == "ahead" and t.is_alive() for t in threading.enumerate())
