"""Shared by the flight-controller tests: free loopback ports, polling, a recording sink."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(predicate: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


class Recorder(Generic[T]):
    """A sink that keeps every message (thread-safe)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.messages: list[T] = []

    def __call__(self, msg: T) -> None:
        with self.lock:
            self.messages.append(msg)

    def __len__(self) -> int:
        with self.lock:
            return len(self.messages)

    def snapshot(self) -> list[T]:
        with self.lock:
            return list(self.messages)
