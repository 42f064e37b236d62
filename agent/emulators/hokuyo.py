"""A Hokuyo UTM-30LX on a pty, speaking SCIP 2.0, with ranges from the hangar simulator.

Answers ``QT BM GD GS MD MS ME PP VV II TM RS SCIP2.0`` like the real sensor (anything else
``0E``); streams at 40 Hz in real time. The sensor timestamp is ms since the emulator started
(24-bit wrap; ``clock_start_ms`` and ``clock_drift_ppm`` move it). Every scan it sends is kept
in :attr:`HokuyoEmulator.sent` as ground truth. Faults: :meth:`corrupt_every`,
:meth:`drop_bytes`, :meth:`stall`, :meth:`unplug` / :meth:`replug`.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from agent.drivers.hokuyo import scip
from agent.emulators.pty import PtyDevice
from agent.sim.samples import ScanSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared.timeutil import NS_PER_S

logger = logging.getLogger(__name__)

DEFAULT_LINK = "/tmp/ttyURG"
N_STEPS = 1081
SCAN_PERIOD_S = 0.025
BEAM0_TO_SEND_S = 1080 / 1440 * SCAN_PERIOD_S
"""The scan is sent once its last step (1080 of 1440 per turn) is measured."""
DMIN_MM = 23
DMAX_MM = 60000
MM_PER_M = 1000.0
ERROR_NO_RETURN = 1
"""Error code sent for a beam without echo (+inf)."""
ERROR_TOO_CLOSE = 2
"""Error code sent for a beam below the simulator's 0.1 m (−inf)."""
MAX_2CHAR_MM = 4095
INTENSITY_RETURN = 2000
"""Intensity sent with every return by ``ME`` (the simulator models no reflectivity)."""
SENSOR_CLOCK_MASK = (1 << 24) - 1
SENT_KEPT = 4000
READ_TIMEOUT_S = 0.05
SINGLE_SCAN_WAIT_S = 0.1
SINGLE_SCAN_POLL_S = 0.002

PP_FIELDS = {
    "MODL": "UTM-30LX",
    "DMIN": str(DMIN_MM),
    "DMAX": str(DMAX_MM),
    "ARES": "1440",
    "AMIN": "0",
    "AMAX": "1080",
    "AFRT": "540",
    "SCAN": "2400",
}
VV_FIELDS = {
    "VEND": "Hokuyo Automatic Co.,Ltd.",
    "PROD": "SOKUIKI Sensor TOP-URG UTM-30LX",
    "FIRM": "1.18.03(13/Jul./2011)",
    "PROT": "SCIP 2.0",
    "SERI": "H0000000 (TAM emulator)",
}


@dataclass(frozen=True)
class SentScan:
    """Ground truth of one scan on the wire."""

    sensor_ms: int
    send_ns: int
    """Host epoch ns when its first byte was written."""
    beam0_ns: int
    """Host epoch ns of its beam 0."""
    ranges_m: npt.NDArray[np.float32]
    """The simulator's ranges (1081,), +inf / −inf as the simulator gave them."""
    values: npt.NDArray[np.int64]
    """The values sent (mm or error codes), after range selection and clustering."""
    corrupted: bool


@dataclass
class _Stream:
    echo: bytes
    start: int
    end: int
    cluster: int
    interval: int
    remaining: int
    n_chars: int
    intensity: bool
    skipped: int = 0


def ranges_to_mm(ranges_m: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Simulator ranges (m; ±inf) → UTM-30LX values: mm, or error codes below DMIN."""
    r = np.asarray(ranges_m, dtype=np.float64)
    mm = np.zeros(r.shape, dtype=np.int64)
    finite = np.isfinite(r)
    mm[finite] = np.clip(np.round(r[finite] * MM_PER_M), DMIN_MM, DMAX_MM).astype(np.int64)
    mm[r == np.inf] = ERROR_NO_RETURN
    mm[r == -np.inf] = ERROR_TOO_CLOSE
    return mm


def _select(
    values: npt.NDArray[np.int64], start: int, end: int, cluster: int
) -> npt.NDArray[np.int64]:
    v = values[start : end + 1]
    c = max(cluster, 1)
    n = -(-v.size // c)
    padded = np.full(n * c, ERROR_NO_RETURN, dtype=np.int64)
    padded[: v.size] = v
    groups = padded.reshape(n, c)
    valid = np.where(groups >= DMIN_MM, groups, np.iinfo(np.int64).max).min(axis=1)
    return np.where(valid == np.iinfo(np.int64).max, groups[:, 0], valid)


def _with_intensity(values: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    intensity = np.where(values >= DMIN_MM, INTENSITY_RETURN, 0)
    return np.stack([values, intensity], axis=1).reshape(-1)


@lru_cache(maxsize=4)
def _cached_scans(scenario: str, seed: int, duration_s: float) -> tuple[ScanSample, ...]:
    sim = HangarSimulator(SCENARIOS[scenario], seed=seed)
    return tuple(e for e in sim.events(duration_s) if isinstance(e, ScanSample))


class HokuyoEmulator:
    """A UTM-30LX behind ``link_path``. ``loop_s`` set: simulate that long once and repeat it
    (cheap, for tests); ``None``: simulate live, forever."""

    def __init__(
        self,
        link_path: str = DEFAULT_LINK,
        scenario: str = "orbit",
        seed: int = 0,
        loop_s: float | None = None,
        clock_start_ms: int = 0,
        clock_drift_ppm: float = 0.0,
        start_ns: int | None = None,
    ) -> None:
        self.link_path = link_path
        self._start_ns = start_ns
        """Wall time of simulation time 0 (share it with the servo and FC emulators); None: now."""
        self._scenario, self._seed, self._loop_s = scenario, seed, loop_s
        self._clock_start_ms = clock_start_ms
        self._clock_rate = 1.0 + clock_drift_ppm * 1e-6
        self.sent: deque[SentScan] = deque(maxlen=SENT_KEPT)
        self.commands: deque[bytes] = deque(maxlen=SENT_KEPT)
        self._pty: PtyDevice | None = None
        self._write_lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._laser_on = False
        self._time_adjust = False
        self._stream: _Stream | None = None
        self._latest: tuple[int, npt.NDArray[np.float32]] | None = None
        self._corrupt_every = 0
        self._drop_scans = 0
        self._drop_n_bytes = 0
        self._stall_until = 0.0
        self._n_scans = 0
        self._wall0 = time.time()
        self._timer_zero = self._wall0

    # --- lifecycle -------------------------------------------------------------------------

    def start(self) -> HokuyoEmulator:
        """Open the pty and start answering; returns self."""
        if self._loop_s is not None:
            _cached_scans(self._scenario, self._seed, self._loop_s)
        self._pty = PtyDevice(self.link_path)
        self._wall0 = self._timer_zero = time.time()
        if self._start_ns is not None:
            self._wall0 = self._start_ns / 1e9
        for target in (self._serve, self._pace):
            t = threading.Thread(target=target, name=f"hokuyo-emu-{target.__name__}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        """Stop the threads and close the pty."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        if self._pty is not None:
            self._pty.close()

    def __enter__(self) -> HokuyoEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- faults ----------------------------------------------------------------------------

    def corrupt_every(self, n: int) -> None:
        """Spoil one data-line checksum in every ``n``-th scan sent (0: never)."""
        self._corrupt_every = n

    def drop_bytes(self, n_scans: int = 1, n_bytes: int = 7) -> None:
        """Lose ``n_bytes`` from the middle of each of the next ``n_scans`` scans."""
        self._drop_n_bytes, self._drop_scans = n_bytes, n_scans

    def stall(self, seconds: float) -> None:
        """Send and answer nothing for ``seconds``; the scans measured meanwhile are lost."""
        self._stall_until = time.monotonic() + seconds

    def unplug(self) -> None:
        """Close the pty and remove the link, as if the USB cable were pulled."""
        with self._state_lock:
            self._stream, self._laser_on, self._time_adjust = None, False, False
        if self._pty is not None:
            self._pty.unplug()

    def replug(self) -> None:
        """Plug back in: a fresh pty behind the same link, sensor in standby."""
        if self._pty is not None:
            self._pty.replug()

    @property
    def streaming(self) -> bool:
        return self._stream is not None

    # --- clock and scans -------------------------------------------------------------------

    def sensor_ms(self, wall_s: float) -> int:
        """The sensor's 24-bit ms timer at host time ``wall_s``."""
        elapsed_ms = (wall_s - self._timer_zero) * MM_PER_M * self._clock_rate
        return (self._clock_start_ms + int(np.floor(elapsed_ms))) & SENSOR_CLOCK_MASK

    def _scans(self) -> Iterator[tuple[float, npt.NDArray[np.float32]]]:
        """(s since start of beam 0, ranges) forever."""
        if self._loop_s is not None:
            scans = _cached_scans(self._scenario, self._seed, self._loop_s)
            sim = HangarSimulator(SCENARIOS[self._scenario], seed=self._seed)
            loop = 0
            while True:
                for s in scans:
                    yield sim.to_s(s.stamp_ns) + loop * len(scans) * SCAN_PERIOD_S, s.ranges
                loop += 1
        sim = HangarSimulator(SCENARIOS[self._scenario], seed=self._seed)
        for e in sim.events(float(1 << 31)):
            if isinstance(e, ScanSample):
                yield sim.to_s(e.stamp_ns), e.ranges

    def _pace(self) -> None:
        for t_s, ranges in self._scans():
            beam0_wall = self._wall0 + t_s
            delay = beam0_wall + BEAM0_TO_SEND_S - time.time()
            if delay > 0 and self._stop.wait(delay):
                return
            if self._stop.is_set():
                return
            stamp = self.sensor_ms(beam0_wall)
            self._latest = (stamp, ranges)
            if time.monotonic() < self._stall_until:
                continue
            self._stream_scan(stamp, beam0_wall, ranges)

    def _stream_scan(self, stamp: int, beam0_wall: float, ranges: npt.NDArray[np.float32]) -> None:
        with self._state_lock:
            st = self._stream
            if st is None:
                return
            if st.skipped < st.interval:
                st.skipped += 1
                return
            st.skipped = 0
            if st.remaining > 0:
                st.remaining -= 1
                if st.remaining == 0:
                    self._stream = None
            echo = st.echo[:13] + b"%02d" % st.remaining + st.echo[15:]
        values = _select(ranges_to_mm(ranges), st.start, st.end, st.cluster)
        if st.n_chars == 2:
            values = np.minimum(values, MAX_2CHAR_MM)
        wire = _with_intensity(values) if st.intensity else values
        body = scip.encode_measurement(stamp, wire, st.n_chars)
        self._n_scans += 1
        corrupted = False
        if self._corrupt_every and self._n_scans % self._corrupt_every == 0:
            i = body.index(scip.LF) + 1 + scip.DATA_LINE_CHARS  # first data line's checksum
            body = (
                body[:i]
                + bytes((scip.CHAR_OFFSET + (body[i] - scip.CHAR_OFFSET + 1) % 64,))
                + body[i + 1 :]
            )
            corrupted = True
        msg = echo + scip.LF + scip.encode_status(scip.STATUS_STREAMING) + scip.LF + body + scip.LF
        if self._drop_scans > 0:
            self._drop_scans -= 1
            mid = len(msg) // 2
            msg = msg[:mid] + msg[mid + self._drop_n_bytes :]
            corrupted = True
        send_ns = time.time_ns()
        self.sent.append(
            SentScan(stamp, send_ns, round(beam0_wall * NS_PER_S), ranges, values, corrupted)
        )
        self._write(msg)

    def _write(self, data: bytes) -> None:
        if self._pty is None:
            return
        with self._write_lock:
            self._pty.write(data)

    # --- commands --------------------------------------------------------------------------

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            assert self._pty is not None
            chunk = self._pty.read(4096, READ_TIMEOUT_S)
            if not chunk:
                continue
            buf += chunk.replace(b"\r", b"\n")
            *lines, buf = buf.split(scip.LF)
            for line in lines:
                if line and time.monotonic() >= self._stall_until:
                    self.commands.append(line)
                    self._write(self._answer(line))

    def _reply(self, echo: bytes, status: str, body: bytes = b"") -> bytes:
        return echo + scip.LF + scip.encode_status(status) + scip.LF + body + scip.LF

    def _answer(self, line: bytes) -> bytes:
        cmd, _, _ = line.partition(b";")
        head = cmd[:2]
        with self._state_lock:
            if cmd == b"SCIP2.0":
                return self._reply(line, scip.STATUS_UNDEFINED_COMMAND)  # already in SCIP 2.0
            if cmd in (b"QT", b"RS"):
                self._stream, self._laser_on, self._time_adjust = None, False, False
                if cmd == b"RS":
                    self._timer_zero, self._clock_start_ms = time.time(), 0
                return self._reply(line, "00")
            if cmd == b"BM":
                status = "02" if self._laser_on else "00"
                self._laser_on = True
                return self._reply(line, status)
            if cmd in (b"PP", b"VV", b"II"):
                return self._reply(line, "00", scip.encode_info(self._info(cmd)))
            if head == b"TM":
                return self._time_adjust_cmd(line, cmd)
            if head in (b"MD", b"MS", b"ME"):
                return self._multi_scan(line, cmd)
        if head in (b"GD", b"GS"):
            return self._single_scan(line, cmd)
        return self._reply(line, scip.STATUS_UNDEFINED_COMMAND)

    def _info(self, cmd: bytes) -> dict[str, str]:
        if cmd == b"PP":
            return PP_FIELDS
        if cmd == b"VV":
            return VV_FIELDS
        now = time.time()
        return {
            "MODL": PP_FIELDS["MODL"],
            "LASR": "ON" if self._laser_on else "OFF",
            "SCSP": "Initial(2400[rpm])",
            "MESM": "Measuring by Normal Mode" if self._laser_on else "Idling",
            "SBPS": "USB only",
            "TIME": scip.encode_int(self.sensor_ms(now), 4).decode("ascii"),
            "STAT": "Stable 000 no error.",
        }

    def _time_adjust_cmd(self, line: bytes, cmd: bytes) -> bytes:
        code = cmd[2:]
        if code == b"0":
            status, self._time_adjust = ("02" if self._time_adjust else "00"), True
            self._stream, self._laser_on = None, False
            return self._reply(line, status)
        if code == b"1":
            if not self._time_adjust:
                return self._reply(line, "04")
            stamp = scip.with_checksum(scip.encode_int(self.sensor_ms(time.time()), 4))
            return self._reply(line, "00", stamp + scip.LF)
        if code == b"2":
            status, self._time_adjust = ("00" if self._time_adjust else "03"), False
            return self._reply(line, status)
        return self._reply(line, "01")

    def _params(self, cmd: bytes, multi: bool) -> tuple[int, int, int, int, int] | str:
        """(start, end, cluster, interval, count) or an error status."""
        fields = [(cmd[2:6], "01"), (cmd[6:10], "02"), (cmd[10:12], "03")]
        if multi:
            fields += [(cmd[12:13], "06"), (cmd[13:15], "07")]
        expected = 15 if multi else 12
        if len(cmd) > expected:
            return "0D"
        out = []
        for text, error in fields:
            if not text.isdigit() or len(text) != (
                1 if error == "06" else 2 if error in ("03", "07") else 4
            ):
                return error
            out.append(int(text))
        start, end = out[0], out[1]
        if end > int(PP_FIELDS["AMAX"]) or start > int(PP_FIELDS["AMAX"]):
            return "04"
        if end < start:
            return "05"
        if not multi:
            out += [0, 0]
        return out[0], out[1], out[2], out[3], out[4]

    def _multi_scan(self, line: bytes, cmd: bytes) -> bytes:
        p = self._params(cmd, multi=True)
        if isinstance(p, str):
            return self._reply(line, p)
        if self._time_adjust:
            return self._reply(line, "10")
        start, end, cluster, interval, count = p
        head = cmd[:2]
        self._laser_on = True
        n_chars = 2 if head == b"MS" else 3
        self._stream = _Stream(line, start, end, cluster, interval, count, n_chars, head == b"ME")
        return self._reply(line, "00")

    def _single_scan(self, line: bytes, cmd: bytes) -> bytes:
        p = self._params(cmd, multi=False)
        if isinstance(p, str):
            return self._reply(line, p)
        if not self._laser_on:
            return self._reply(line, "10")
        before = self._latest  # like the sensor: answer with the next scan measured
        deadline = time.monotonic() + SINGLE_SCAN_WAIT_S
        while self._latest is before and time.monotonic() < deadline:
            time.sleep(SINGLE_SCAN_POLL_S)
        if self._latest is None:
            return self._reply(line, "10")
        start, end, cluster, _, _ = p
        stamp, ranges = self._latest
        n_chars = 2 if cmd[1:2] == b"S" else 3
        values = _select(ranges_to_mm(ranges), start, end, cluster)
        if n_chars == 2:
            values = np.minimum(values, MAX_2CHAR_MM)
        return self._reply(line, "00", scip.encode_measurement(stamp, values, n_chars))


def main(argv: list[str] | None = None) -> None:
    """Run an emulated UTM-30LX until Ctrl-C."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--link", default=DEFAULT_LINK)
    parser.add_argument("--scenario", default="orbit", choices=sorted(SCENARIOS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    with HokuyoEmulator(args.link, args.scenario, args.seed):
        logger.info("UTM-30LX emulator on %s; Ctrl-C to stop", args.link)
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            logger.info("stopped")


if __name__ == "__main__":
    main()
