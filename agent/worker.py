"""One background thread per device (driver or emulator): start, close, context manager."""

from __future__ import annotations

import threading
from typing import Self

JOIN_TIMEOUT_S = 2.0
"""``close`` waits this long for the thread; a stuck device never keeps the process alive."""


class Worker:
    """Subclasses call :meth:`_init_worker` in ``__init__``, implement ``_run`` (loop until
    ``self._stop`` is set) and may override ``_after_stop`` to release their resources."""

    _stop: threading.Event
    _thread: threading.Thread

    def _init_worker(self, name: str) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def _after_stop(self) -> None:
        """Release sockets, ptys, … once the thread has stopped (or timed out)."""

    def start(self) -> Self:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=JOIN_TIMEOUT_S)
        self._after_stop()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
