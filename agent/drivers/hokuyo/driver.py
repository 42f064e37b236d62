"""Hokuyo UTM-30LX driver over USB serial (SCIP 2.0), producing ``LaserScan`` messages.

On connect: ``\\n``, ``QT``, ``SCIP2.0`` (``0E`` from a sensor already in SCIP 2.0 is fine),
``VV``/``PP``/``II`` (the model must be a UTM-30LX), then ``MD0000108000000`` (all 1081 steps,
3-char values, no clustering, every scan, forever). A reader thread decodes every scan, checks
every checksum, counts and drops bad ones, maps the sensor clock to host time
(:class:`SensorClock`) and hands ``LaserScan`` messages to the callback. A vanished device is
reopened with backoff; a silent one is reported ``stalled`` and restarted.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import serial

from agent.drivers.hokuyo import scip
from agent.drivers.hokuyo.clock import SensorClock
from shared import msgs
from shared.conversions import HOKUYO_BEAMS, HOKUYO_RANGE_MAX_M, laser_scan_msg

logger = logging.getLogger(__name__)

EXPECTED_MODEL = "UTM-30LX"
STREAM_COMMAND = b"MD0000108000000"
"""Steps 0–1080, cluster 00, every scan (interval 0), scans 00 = until ``QT``."""
N_CHARS = 3
BAUD = 115200
"""Ignored by the UTM-30LX's USB CDC port; any value works."""
SERIAL_TIMEOUT_S = 0.02
REPLY_TIMEOUT_S = 1.0
SCAN_PERIOD_S = 0.025
BEAM0_TO_SEND_S = 1080 / 1440 * SCAN_PERIOD_S
"""The sensor sends a scan once its last step is measured; the clock fit removes the rest."""
STALL_S = 0.3
"""No scan for this long: state ``stalled``."""
RESTART_S = 1.5
"""No scan for this long: reconnect (close, reopen, handshake)."""
RATE_WINDOW_S = 1.0
BACKOFF_MIN_S = 0.05
BACKOFF_MAX_S = 2.0
MM_PER_M = 1000.0
MAX_BUFFER_BYTES = 1 << 16

ScanCallback = Callable[[msgs.LaserScan], None]


class HokuyoError(scip.ScipError):
    """The sensor answered wrongly during the handshake (wrong model, bad status)."""


@dataclass(frozen=True)
class HokuyoStats:
    """Health for the status message."""

    state: str
    """``connecting`` | ``streaming`` | ``stalled`` | ``disconnected`` | ``stopped``."""
    rate_hz: float
    scans: int
    dropped: int
    corrupt: int
    reconnects: int
    last_error: str


def ranges_from_values(values: npt.NDArray[np.int64], dmin_mm: int) -> npt.NDArray[np.float32]:
    """Sensor values → metres: error codes (< DMIN) and beyond 30 m become +inf (REP-117)."""
    r = values.astype(np.float32) / np.float32(MM_PER_M)
    bad = (values < dmin_mm) | (r > np.float32(HOKUYO_RANGE_MAX_M))
    r[bad] = np.inf
    return r


class HokuyoDriver:
    """Reads a UTM-30LX at ``port`` in a thread; ``on_scan`` gets every good ``LaserScan``."""

    def __init__(self, port: str, on_scan: ScanCallback) -> None:
        self.port = port
        self._on_scan = on_scan
        self.info: dict[str, dict[str, str]] = {}
        self.clock = SensorClock()
        self._dmin_mm = 0
        self._ser: serial.Serial | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._state = "stopped"
        self._arrivals: deque[float] = deque(maxlen=256)
        self._scans = self._dropped = self._corrupt = self._reconnects = 0
        self._corrupt_since_good = 0
        self._last_stamp_ms: int | None = None
        self._last_error = ""
        self._buf = bytearray()

    # --- public ----------------------------------------------------------------------------

    def start(self) -> HokuyoDriver:
        self._stop.clear()
        self._state = "connecting"
        self._thread = threading.Thread(target=self._run, name="hokuyo-driver", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._state = "stopped"

    def __enter__(self) -> HokuyoDriver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def state(self) -> str:
        if self._state == "streaming" and self._since_last_scan() > STALL_S:
            return "stalled"
        return self._state

    @property
    def rate_hz(self) -> float:
        """Scans per second over the last second."""
        now = time.monotonic()
        return sum(1 for t in list(self._arrivals) if now - t <= RATE_WINDOW_S) / RATE_WINDOW_S

    @property
    def native_thread_id(self) -> int | None:
        """OS id of the reader thread (for per-thread CPU accounting)."""
        return self._thread.native_id if self._thread is not None else None

    def stats(self) -> HokuyoStats:
        return HokuyoStats(
            self.state, self.rate_hz, self._scans, self._dropped, self._corrupt,
            self._reconnects, self._last_error,
        )  # fmt: skip

    # --- thread ----------------------------------------------------------------------------

    def _since_last_scan(self) -> float:
        return time.monotonic() - self._arrivals[-1] if self._arrivals else float("inf")

    def _run(self) -> None:
        backoff = BACKOFF_MIN_S
        first = True
        while not self._stop.is_set():
            if not first:
                self._reconnects += 1
            first = False
            try:
                self._connect()
                backoff = BACKOFF_MIN_S
                self._stream()
            except (serial.SerialException, OSError, scip.ScipError) as e:
                self._last_error = f"{type(e).__name__}: {e}"
                logger.warning("UTM-30LX on %s: %s; retrying in %.2f s", self.port, e, backoff)
            self._close()
            if self._stop.is_set():
                break
            self._state = "disconnected"
            self._stop.wait(backoff)
            backoff = min(backoff * 2.0, BACKOFF_MAX_S)
        self._close()
        self._state = "stopped"

    def _close(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                if self._ser.is_open and self._state == "streaming" and self._stop.is_set():
                    self._ser.write(b"QT\n")
                self._ser.close()
            self._ser = None

    def _connect(self) -> None:
        self._state = "connecting"
        self._ser = serial.Serial(self.port, BAUD, timeout=SERIAL_TIMEOUT_S, write_timeout=1.0)
        self._ser.reset_input_buffer()
        self._buf.clear()
        self._ser.write(b"\n")
        self._command(b"QT", ("00",))
        self._command(b"SCIP2.0", ("0", "00", scip.STATUS_UNDEFINED_COMMAND))
        for cmd in (b"VV", b"PP", b"II"):
            self.info[cmd.decode()] = scip.parse_info(self._command(cmd, ("00",)).lines)
        pp = self.info["PP"]
        model = pp.get("MODL", "")
        if not model.startswith(EXPECTED_MODEL):
            raise HokuyoError(f"expected a {EXPECTED_MODEL}, the sensor says {model!r}")
        try:
            self._dmin_mm = int(pp["DMIN"])
            steps = int(pp["AMAX"]) - int(pp["AMIN"]) + 1
        except (KeyError, ValueError) as e:
            raise HokuyoError(f"bad PP reply {pp}") from e
        if steps != HOKUYO_BEAMS:
            raise HokuyoError(f"sensor has {steps} steps, expected {HOKUYO_BEAMS}")
        self._command(STREAM_COMMAND, ("00",))
        self._last_stamp_ms = None
        self._state = "streaming"
        self._arrivals.append(time.monotonic())  # the stall timer starts now
        logger.info("UTM-30LX on %s streaming (%s)", self.port, self.info["VV"].get("FIRM", "?"))

    def _read_messages(self) -> list[tuple[bytes, float]]:
        """Complete replies received so far, each with its host receive time (epoch s)."""
        assert self._ser is not None
        chunk = self._ser.read(max(1, self._ser.in_waiting))
        if not chunk:
            return []
        now = time.time()
        self._buf += chunk
        out = []
        while (end := self._buf.find(scip.END)) >= 0:
            out.append((bytes(self._buf[:end]).lstrip(scip.LF), now))
            del self._buf[: end + 2]
        if len(self._buf) > MAX_BUFFER_BYTES:
            self._buf.clear()
            self._corrupt += 1
        return out

    def _command(self, cmd: bytes, ok: tuple[str, ...]) -> scip.Reply:
        assert self._ser is not None
        self._ser.write(cmd + scip.LF)
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while time.monotonic() < deadline and not self._stop.is_set():
            for message, _ in self._read_messages():
                try:
                    reply = scip.parse_reply(message)
                except scip.ScipError:
                    continue
                if reply.echo != cmd:
                    continue  # stale stream data or an earlier reply
                if reply.status not in ok:
                    raise HokuyoError(f"{cmd.decode()} answered status {reply.status!r}")
                return reply
        raise HokuyoError(f"no reply to {cmd.decode()} within {REPLY_TIMEOUT_S} s")

    def _stream(self) -> None:
        while not self._stop.is_set():
            for message, receive_s in self._read_messages():
                self._handle(message, receive_s)
            if self._since_last_scan() > RESTART_S:
                raise HokuyoError(f"no scan for {RESTART_S} s")

    def _handle(self, message: bytes, receive_s: float) -> None:
        try:
            reply = scip.parse_reply(message)
            if not reply.echo.startswith(STREAM_COMMAND[:13]):
                logger.debug("ignored reply %r", reply.echo[:20])
                return
            if reply.status != scip.STATUS_STREAMING:
                raise scip.ScipError(f"scan status {reply.status!r}")
            stamp_ms, values = scip.parse_measurement(reply, N_CHARS)
            if values.size != HOKUYO_BEAMS:
                raise scip.ScipError(f"scan of {values.size} steps")
        except scip.ScipError as e:
            self._corrupt += 1
            self._corrupt_since_good += 1
            self._last_error = f"corrupt scan: {e}"
            logger.debug("dropped a corrupt scan: %s", e)
            return
        self._count_gap(stamp_ms)
        receive_ns = round(receive_s * 1e9)
        beam0_ns = self.clock.update(stamp_ms, receive_ns) - round(BEAM0_TO_SEND_S * 1e9)
        scan = laser_scan_msg(beam0_ns, ranges_from_values(values, self._dmin_mm))
        self._scans += 1
        self._arrivals.append(time.monotonic())
        try:
            self._on_scan(scan)
        except Exception:  # the consumer's bug must not stop the sensor
            logger.exception("scan callback failed")

    def _count_gap(self, stamp_ms: int) -> None:
        if self._last_stamp_ms is not None:
            gap_ms = (stamp_ms - self._last_stamp_ms) % (1 << 24)
            missing = max(0, round(gap_ms / (SCAN_PERIOD_S * MM_PER_M)) - 1)
            self._dropped += max(0, missing - self._corrupt_since_good)
        self._last_stamp_ms = stamp_ms
        self._corrupt_since_good = 0
