"""``tam process``: registration + odometry + mapping over a raw log, as fast as it can.

Scans are fed in time order through the same :class:`SweepAssembler` and :class:`LidarOdometry`
the live agent uses; the corrected trajectory comes out at RO's rate.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import TamConfig
from agent.odometry.tracker import LidarOdometry, SweepResult
from agent.offline.log_data import PoseSeries, RawLogData

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class ProcessResult:
    trajectory: PoseSeries
    sweeps: list[SweepResult]
    log_duration_s: float
    processing_s: float
    knots_smoothed: int = 0
    """Sweep knots the hindsight pose graph moved by more than a millimetre."""

    @property
    def ms_per_sweep(self) -> float:
        """Median processing time of one sweep (registration of its scans excluded)."""
        if not self.sweeps:
            return float("nan")
        return float(np.median([s.health.processing_ms for s in self.sweeps]))

    @property
    def real_time_factor(self) -> float:
        return self.log_duration_s / self.processing_s if self.processing_s > 0 else float("inf")


def process_log(data: RawLogData, config: TamConfig, *, progress: bool = False) -> ProcessResult:
    """Run the TAM pipeline over a loaded raw log."""
    started = time.perf_counter()
    encoder = EncoderTrack(
        data.zero_angle_rad, keep_s=0.0, smoothing_s=config.registration.encoder_smoothing_s
    )
    encoder.append(data.encoder_stamps_ns, data.encoder_raw_rad)
    assembler = SweepAssembler(encoder, data.T_base_mount, config.registration)
    odometry = LidarOdometry(config)
    odometry.ro.append(data.ro.stamps_ns, data.ro.T)
    results: list[SweepResult] = []
    for scan in tqdm(data.scans, unit="scan", disable=not progress, desc="processing"):
        for sweep in assembler.add_scan(scan):
            if odometry.ready_for(sweep) and not odometry.seeds_badly(sweep):
                results.append(odometry.process(sweep))
    knots_smoothed = odometry.smooth()
    trajectory = PoseSeries(data.ro.stamps_ns, odometry.corrected_poses(data.ro.stamps_ns))
    elapsed = time.perf_counter() - started
    return ProcessResult(trajectory, results, data.duration_s, elapsed, knots_smoothed)
