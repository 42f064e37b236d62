"""Sweeps of a raw log registered into ``base_link`` with a trial zero angle."""

from __future__ import annotations

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import Sweep, SweepAssembler
from agent.odometry.config import RegistrationConfig
from agent.offline.log_data import RawLogData


def log_sweeps(
    data: RawLogData, zero_angle_rad: float, config: RegistrationConfig | None = None
) -> list[Sweep]:
    """Every complete half turn of ``data``, its points computed with ``zero_angle_rad``."""
    config = config or RegistrationConfig()
    encoder = EncoderTrack(zero_angle_rad, keep_s=0.0, smoothing_s=config.encoder_smoothing_s)
    encoder.append(data.encoder_stamps_ns, data.encoder_raw_rad)
    assembler = SweepAssembler(encoder, data.T_base_mount, config)
    out: list[Sweep] = []
    for scan in data.scans:
        out.extend(assembler.add_scan(scan))
    return out
