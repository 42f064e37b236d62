"""Dynamixel MX-28 emulator on a pseudo-terminal: protocol 1.0 or 2.0, byte-exact packets.

Speaks the instruction/status packets the ROBOTIS SDK sends and expects (PING, READ, WRITE, and
REBOOT on 2.0): protocol 1.0 ``FF FF id len inst params ~sum``, protocol 2.0
``FF FF FD 00 id len_l len_h inst params crc_l crc_h`` with CRC-16 (poly 0x8005) and byte
stuffing. Starts with torque off like the real servo; the shaft turns only with torque on in
wheel mode (1.0: both angle limits 0) or velocity mode (2.0: Operating Mode 1). While it turns at
its nominal π rad/s it follows the simulator's :class:`~agent.sim.servo.ServoModel` exactly (so a
laser emulator driven by the same simulator sees the same angle); other speeds scale it.

Faults (:class:`DxlFaults`, change them at any time): corrupted checksums, dropped bytes, stall
(no replies), speed sag, overheat (temperature above the limit, the hardware-error bit, torque
shut down), other hardware errors (their bits, torque shut down);
:meth:`DynamixelEmulator.unplug` / :meth:`~DynamixelEmulator.replug` close and reopen the pty.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from agent.emulators.pty import PtyDevice
from agent.sim.servo import ENCODER_TICK_RAD, NOMINAL_SPEED_RAD_S, ServoModel
from agent.worker import Worker

logger = logging.getLogger(__name__)

DEFAULT_LINK = "/tmp/ttyDXL"
MODEL_MX28_P1 = 29
MODEL_MX28_P2 = 30
"""MX-28(2.0) firmware reports model 30."""
FIRMWARE_VERSION = 41
P1_SPEED_UNIT_RAD_S = 0.114 * 2.0 * np.pi / 60.0
P2_SPEED_UNIT_RAD_S = 0.229 * 2.0 * np.pi / 60.0
NORMAL_TEMPERATURE_C = 42
OVERHEAT_TEMPERATURE_C = 85
TEMPERATURE_LIMIT_C = 80
SUPPLY_DECIVOLT = 120
NOMINAL_MATCH_FRACTION = 0.01
"""A command within 1 % of π rad/s turns the shaft at the simulator's nominal speed."""
HW_ERROR_OVERHEAT = 0x04
P2_ERROR_ACCESS = 0x07
P2_ERROR_ALERT = 0x80
_POLL_S = 0.05
_INST_PING, _INST_READ, _INST_WRITE, _INST_REBOOT, _INST_STATUS = 0x01, 0x02, 0x03, 0x08, 0x55
_P1, _P2 = 1, 2

# Control-table addresses (MX-28 protocol 1.0 / MX-28(2.0)).
P1_MODEL, P1_CW_LIMIT, P1_CCW_LIMIT, P1_TEMP_LIMIT, P1_SHUTDOWN = 0, 6, 8, 11, 18
P1_TORQUE, P1_MOVING_SPEED, P1_POSITION, P1_SPEED, P1_VOLTAGE, P1_TEMPERATURE = (
    24,
    32,
    36,
    38,
    42,
    43,
)
P2_MODEL, P2_OPERATING_MODE, P2_TEMP_LIMIT, P2_VELOCITY_LIMIT, P2_SHUTDOWN = 0, 11, 31, 44, 63
P2_TORQUE, P2_HW_ERROR, P2_GOAL_VELOCITY = 64, 70, 104
P2_VELOCITY, P2_POSITION, P2_VOLTAGE, P2_TEMPERATURE = 128, 132, 144, 146
P2_EEPROM_END = 64
TABLE_SIZE = 256


def _crc16_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc16_table()


def crc16(data: bytes) -> int:
    """Dynamixel protocol 2.0 CRC-16 (poly 0x8005, init 0, not reflected)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def p1_checksum(body: bytes) -> int:
    """Protocol 1.0 checksum of ``id len inst/err params``."""
    return ~sum(body) & 0xFF


def stuff(payload: bytes) -> bytes:
    """Protocol 2.0 byte stuffing: FF FF FD → FF FF FD FD."""
    return payload.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(payload: bytes) -> bytes:
    return payload.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


@dataclass
class DxlFaults:
    """Injected faults; fractions are per reply."""

    corrupt_fraction: float = 0.0
    drop_fraction: float = 0.0
    """Replies that lose a byte."""
    stalled: bool = False
    speed_factor: float = 1.0
    """Actual / commanded speed, e.g. 0.92 for an 8 % sag."""
    overheated: bool = False
    hardware_error: int = 0
    """Further hardware-error bits the servo reports (e.g. 0x20, overload: the same bit in 1.0's
    status error and 2.0's Hardware Error Status); torque shuts down as for an overheat."""

    def error_bits(self) -> int:
        return (HW_ERROR_OVERHEAT if self.overheated else 0) | self.hardware_error


class DynamixelEmulator(Worker):
    """One MX-28 on a pty at ``link_path``; serves in a thread after :meth:`start`."""

    def __init__(
        self,
        link_path: str = DEFAULT_LINK,
        *,
        protocol: int = _P1,
        dxl_id: int = 1,
        servo: ServoModel | None = None,
        start_ns: int | None = None,
        seed: int = 0,
    ) -> None:
        if protocol not in (_P1, _P2):
            raise ValueError(f"protocol must be 1 or 2, got {protocol}")
        self.protocol = protocol
        self.dxl_id = dxl_id
        self.faults = DxlFaults()
        self.servo = servo or ServoModel(np.random.default_rng([seed, 0]))
        self.start_ns = time.time_ns() if start_ns is None else start_ns
        self.requests = 0
        self._rng = np.random.default_rng([seed, 1])
        self._lock = threading.Lock()
        self._table = bytearray(TABLE_SIZE)
        self._init_table()
        self._anchor_s, self._anchor_rad, self._gain = 0.0, self._model_angle(0.0), 0.0
        self._pty = PtyDevice(link_path)
        self._init_worker("dxl-emulator")

    def _init_table(self) -> None:
        t = self._table
        if self.protocol == _P1:
            t[P1_MODEL : P1_MODEL + 2] = MODEL_MX28_P1.to_bytes(2, "little")
            t[2], t[3] = FIRMWARE_VERSION, self.dxl_id
            t[P1_CCW_LIMIT : P1_CCW_LIMIT + 2] = (4095).to_bytes(2, "little")
            t[P1_TEMP_LIMIT], t[P1_SHUTDOWN] = TEMPERATURE_LIMIT_C, 0x24
        else:
            t[P2_MODEL : P2_MODEL + 2] = MODEL_MX28_P2.to_bytes(2, "little")
            t[6], t[7], t[P2_OPERATING_MODE] = FIRMWARE_VERSION, self.dxl_id, 3
            t[P2_TEMP_LIMIT], t[P2_SHUTDOWN] = TEMPERATURE_LIMIT_C, 0x34
            t[P2_VELOCITY_LIMIT : P2_VELOCITY_LIMIT + 4] = (230).to_bytes(4, "little")

    @property
    def link_path(self) -> str:
        return self._pty.link_path

    def _run(self) -> None:
        self._serve()

    def _after_stop(self) -> None:
        self._pty.close()

    def unplug(self) -> None:
        """Pull the cable: the pty closes and its symlink disappears."""
        with self._lock:
            self._pty.unplug()

    def replug(self) -> None:
        with self._lock:
            self._pty.replug()

    # --- shaft model -------------------------------------------------------------------------

    def _now_s(self) -> float:
        return (time.time_ns() - self.start_ns) / 1e9

    def _commanded_rad_s(self) -> float:
        t = self._table
        if self.protocol == _P1:
            wheel = t[P1_CW_LIMIT : P1_CCW_LIMIT + 2] == b"\x00\x00\x00\x00"
            raw = int.from_bytes(t[P1_MOVING_SPEED : P1_MOVING_SPEED + 2], "little")
            sign = -1.0 if raw & 0x400 else 1.0
            return sign * (raw & 0x3FF) * P1_SPEED_UNIT_RAD_S if wheel else 0.0
        if t[P2_OPERATING_MODE] != 1:
            return 0.0
        raw = int.from_bytes(t[P2_GOAL_VELOCITY : P2_GOAL_VELOCITY + 4], "little", signed=True)
        limit = int.from_bytes(t[P2_VELOCITY_LIMIT : P2_VELOCITY_LIMIT + 4], "little")
        return float(np.clip(raw, -limit, limit)) * P2_SPEED_UNIT_RAD_S

    def _torque_on(self) -> bool:
        return bool(self._table[P1_TORQUE if self.protocol == _P1 else P2_TORQUE])

    def _target_gain(self) -> float:
        """Shaft speed as a multiple of the simulator model's nominal-speed motion."""
        if not self._torque_on():
            return 0.0
        gain = self._commanded_rad_s() / NOMINAL_SPEED_RAD_S
        if abs(gain - 1.0) < NOMINAL_MATCH_FRACTION:
            gain = 1.0
        return gain * self.faults.speed_factor

    def _model_angle(self, t_s: float) -> float:
        return float(self.servo.angle(np.array([t_s]))[0])

    def _update_shaft(self, now_s: float) -> None:
        gain = self._target_gain()
        if gain == self._gain:
            return
        angle = self._shaft_angle(now_s)
        if self._gain == 0.0 and gain == 1.0:
            angle = self._model_angle(now_s)  # spun up: in phase with the simulator again
        self._anchor_s, self._anchor_rad, self._gain = now_s, angle, gain

    def _shaft_angle(self, now_s: float) -> float:
        swept = self._model_angle(now_s) - self._model_angle(self._anchor_s)
        return self._anchor_rad + self._gain * swept

    def true_angle_rad(self, stamp_ns: int) -> float:
        """The true continuous shaft angle at an epoch time (rad), for tests."""
        with self._lock:
            return self._shaft_angle((stamp_ns - self.start_ns) / 1e9)

    def _refresh_live(self) -> None:
        now_s = self._now_s()
        self._update_shaft(now_s)
        overheated = self.faults.overheated
        t = self._table
        temperature = OVERHEAT_TEMPERATURE_C if overheated else NORMAL_TEMPERATURE_C
        shutdown = t[P1_SHUTDOWN if self.protocol == _P1 else P2_SHUTDOWN]
        if shutdown & self.faults.error_bits() and self._torque_on():
            t[P1_TORQUE if self.protocol == _P1 else P2_TORQUE] = 0
            self._update_shaft(now_s)
        angle = self._shaft_angle(now_s)
        speed = self._gain * float(self.servo.speed(np.array([now_s]))[0])
        ticks = round(angle / ENCODER_TICK_RAD)
        if self.protocol == _P1:
            units = min(round(abs(speed) / P1_SPEED_UNIT_RAD_S), 1023)
            units |= 0x400 if speed < 0 else 0
            t[P1_POSITION : P1_POSITION + 2] = (ticks % 4096).to_bytes(2, "little")
            t[P1_SPEED : P1_SPEED + 2] = units.to_bytes(2, "little")
            t[P1_VOLTAGE], t[P1_TEMPERATURE] = SUPPLY_DECIVOLT, temperature
        else:
            pos = (ticks + 2**31) % 2**32 - 2**31
            t[P2_POSITION : P2_POSITION + 4] = pos.to_bytes(4, "little", signed=True)
            units = round(speed / P2_SPEED_UNIT_RAD_S)
            t[P2_VELOCITY : P2_VELOCITY + 4] = units.to_bytes(4, "little", signed=True)
            t[P2_VOLTAGE : P2_VOLTAGE + 2] = SUPPLY_DECIVOLT.to_bytes(2, "little")
            t[P2_TEMPERATURE] = temperature
            t[P2_HW_ERROR] = self.faults.error_bits()

    # --- packets -------------------------------------------------------------------------------

    def _serve(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            chunk = self._pty.read(1024, _POLL_S)
            if not chunk:
                continue
            buffer += chunk
            with self._lock:
                buffer = self._consume(buffer)

    def _consume(self, buffer: bytes) -> bytes:
        """Answer every complete packet in ``buffer``; return the unparsed rest."""
        header = b"\xff\xff" if self.protocol == _P1 else b"\xff\xff\xfd\x00"
        while True:
            start = buffer.find(header)
            if start < 0:
                return buffer[-(len(header) - 1) :]
            buffer = buffer[start:]
            if self.protocol == _P1:
                if len(buffer) < 4 or len(buffer) < 4 + buffer[3]:
                    return buffer
                size = 4 + buffer[3]
                packet, buffer = buffer[:size], buffer[size:]
                if p1_checksum(packet[2:-1]) != packet[-1]:
                    continue
                self._handle(packet[2], packet[4], packet[5:-1])
            else:
                if len(buffer) < 7:
                    return buffer
                size = 7 + int.from_bytes(buffer[5:7], "little")
                if len(buffer) < size:
                    return buffer
                packet, buffer = buffer[:size], buffer[size:]
                if crc16(packet[:-2]) != int.from_bytes(packet[-2:], "little"):
                    continue
                body = unstuff(packet[7:-2])
                self._handle(packet[4], body[0], body[1:])

    def _handle(self, dxl_id: int, inst: int, params: bytes) -> None:
        if dxl_id != self.dxl_id:
            return
        self.requests += 1
        self._refresh_live()
        error, reply = 0, b""
        t = self._table
        if inst == _INST_PING:
            reply = b"" if self.protocol == _P1 else bytes(t[0:2]) + bytes([t[6]])
        elif inst == _INST_READ:
            if self.protocol == _P1:
                address, length = params[0], params[1]
            else:
                address, length = (
                    int.from_bytes(params[0:2], "little"),
                    int.from_bytes(params[2:4], "little"),
                )
            reply = bytes(t[address : address + length]).ljust(length, b"\x00")
        elif inst == _INST_WRITE:
            error = self._write(params)
        elif inst == _INST_REBOOT and self.protocol == _P2:
            self._table = bytearray(TABLE_SIZE)
            self._init_table()
            self._update_shaft(self._now_s())
        else:
            error = 0x40 if self.protocol == _P1 else 0x02
        self._reply(error, reply)

    def _write(self, params: bytes) -> int:
        if self.protocol == _P1:
            address, data = params[0], params[1:]
        else:
            address, data = int.from_bytes(params[0:2], "little"), params[2:]
            if address < P2_EEPROM_END and self._torque_on():
                return P2_ERROR_ACCESS
        self._table[address : address + len(data)] = data
        self._update_shaft(self._now_s())
        return 0

    def _reply(self, error: int, params: bytes) -> None:
        hw_error = self.faults.error_bits()
        if self.protocol == _P1:
            body = bytes([self.dxl_id, len(params) + 2, error | hw_error])
            packet = b"\xff\xff" + body + params + bytes([p1_checksum(body + params)])
        else:
            error |= P2_ERROR_ALERT if hw_error else 0
            payload = stuff(bytes([_INST_STATUS, error]) + params)
            head = (
                b"\xff\xff\xfd\x00"
                + bytes([self.dxl_id])
                + (len(payload) + 2).to_bytes(2, "little")
            )
            packet = head + payload
            packet += crc16(packet).to_bytes(2, "little")
        self._pty.write(self._inject(packet))

    def _inject(self, packet: bytes) -> bytes:
        f = self.faults
        if f.stalled:
            return b""
        data = bytearray(packet)
        if self._rng.random() < f.corrupt_fraction:
            data[-1] ^= 0x5A
        if self._rng.random() < f.drop_fraction:
            del data[int(self._rng.integers(2, len(data)))]
        return bytes(data)


def main(argv: list[str] | None = None) -> int:
    """Run an MX-28 emulator until Ctrl-C: ``python -m agent.emulators.dynamixel``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--link", default=DEFAULT_LINK)
    parser.add_argument("--protocol", type=int, choices=(1, 2), default=1)
    parser.add_argument("--id", type=int, default=1)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    with DynamixelEmulator(args.link, protocol=args.protocol, dxl_id=args.id):
        logger.info("MX-28 (protocol %d.0, id %d) on %s", args.protocol, args.id, args.link)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
