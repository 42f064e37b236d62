"""A pseudo-terminal with a stable symlink, so an emulator looks like a plugged-in serial device.

``PtyDevice("/tmp/ttyURG")`` opens a raw pty and points the link at its slave side; a client
opens the link like any serial port. ``unplug()`` closes the pty and removes the link (the
client's reads fail, as when a USB cable is pulled); ``replug()`` opens a fresh one behind the
same link. The emulator keeps its own slave fd open, so reads never fail while nobody listens.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import termios
import threading
import time
import tty

logger = logging.getLogger(__name__)

WRITE_TIMEOUT_S = 0.2
"""A write the client does not drain within this is cut short (a real device drops it too)."""


class PtyDevice:
    """The device end of a pty behind ``link_path``. Thread-safe for one reader + one writer."""

    def __init__(self, link_path: str) -> None:
        self.link_path = link_path
        self._lock = threading.Lock()
        self._master = -1
        self._slave = -1
        self._open()

    def _open(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.link_path)
        os.symlink(os.ttyname(slave), self.link_path)
        self._master, self._slave = master, slave
        logger.info("pty %s → %s", self.link_path, os.ttyname(slave))

    @property
    def fd(self) -> int:
        """The master fd (−1 while unplugged), e.g. for ``select``."""
        return self._master

    @property
    def plugged(self) -> bool:
        return self._master >= 0

    def read(self, n: int, timeout: float) -> bytes:
        """Up to ``n`` bytes the client wrote; ``b""`` after ``timeout`` s or while unplugged."""
        fd = self._master
        if fd < 0:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
            return os.read(fd, n) if ready else b""
        except (OSError, ValueError):
            return b""

    def write(self, data: bytes, timeout: float = WRITE_TIMEOUT_S) -> int:
        """Write to the client; returns the bytes written (fewer if it stops draining)."""
        done, deadline = 0, time.monotonic() + timeout
        view = memoryview(data)
        while done < len(data):
            fd = self._master
            if fd < 0:
                break
            try:
                _, ready, _ = select.select([], [fd], [], max(0.0, deadline - time.monotonic()))
                if not ready:
                    break
                done += os.write(fd, view[done:])
            except BlockingIOError:
                continue
            except (OSError, ValueError):
                break
        return done

    def unplug(self) -> None:
        """Close the pty and remove the link, as if the device's cable were pulled."""
        with self._lock:
            master, slave = self._master, self._slave
            self._master = self._slave = -1
            for fd in (slave, master):
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            with contextlib.suppress(FileNotFoundError):
                if os.path.islink(self.link_path):
                    os.unlink(self.link_path)

    def replug(self) -> None:
        """Open a fresh pty behind the same link (no-op if plugged)."""
        with self._lock:
            if self._master < 0:
                self._open()

    def close(self) -> None:
        """Unplug for good."""
        self.unplug()

    def __enter__(self) -> PtyDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
