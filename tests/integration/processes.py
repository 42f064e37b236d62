"""Running ``tam`` as a user does, from tests: the command line, free ports, polling."""

from __future__ import annotations

import shutil
import socket
import sys
import time
from collections.abc import Callable
from typing import Any


def tam_command(*args: str) -> list[str]:
    """``tam <args>`` (the installed script, else ``python -m agent.cli``)."""
    tam = shutil.which("tam")
    return [tam, *args] if tam else [sys.executable, "-m", "agent.cli", *args]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def poll(condition: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """``condition()``'s first truthy value, polled until ``timeout_s``; AssertionError after."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
