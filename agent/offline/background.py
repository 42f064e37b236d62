"""Run an iterator on a background thread, a few items ahead of its consumer.

``tam process`` registers sweeps (scan decoding, deskew, features: ~12 ms a sweep) while the
odometry matches the previous one. Both are mostly NumPy and KD-tree work that release the GIL,
so on a machine with a second core the two overlap (a 60 s log: ~0.5 s less end to end); the
results are the same, in the same order.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Generator, Iterable
from typing import TypeVar

T = TypeVar("T")

_DONE = object()
POLL_S = 0.1
"""How often a blocked producer checks whether the consumer has gone."""


def spare_core() -> bool:
    """Whether this process may run on more than one core (a pinned benchmark may not)."""
    try:
        return len(os.sched_getaffinity(0)) > 1
    except AttributeError:  # no affinity API (macOS)
        return (os.cpu_count() or 1) > 1


def ahead(items: Iterable[T], depth: int = 4) -> Generator[T, None, None]:
    """``items`` in order, produced on a daemon thread at most ``depth`` ahead; an exception
    raised while producing is re-raised here, and closing this generator stops the thread."""
    buffer: queue.Queue[object] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                buffer.put(item, timeout=POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put(exc)
            return
        put(_DONE)

    thread = threading.Thread(target=produce, name="ahead", daemon=True)
    thread.start()
    try:
        while True:
            item = buffer.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item  # type: ignore[misc]
    finally:
        stop.set()
        thread.join(timeout=1.0)
