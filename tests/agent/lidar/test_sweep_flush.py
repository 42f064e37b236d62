"""End of data: the partial sweep in progress is emitted when it covers enough of a half turn."""

from __future__ import annotations

import numpy as np
import pytest

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import Scan, Sweep, SweepAssembler
from agent.odometry.config import RegistrationConfig
from agent.sim import laser_geometry as lg
from agent.sim.servo import ServoModel

NS = 1_000_000_000
SCAN_PERIOD_NS = 25_000_000
READINGS_END_S = 5.3


def _assemble(
    last_scan_s: float, config: RegistrationConfig, readings_end_s: float = READINGS_END_S
) -> tuple[list[Sweep], list[Sweep]]:
    """Sweeps while the scans come in, then what :meth:`SweepAssembler.flush` adds; the servo's
    readings stop at ``readings_end_s`` (a half turn ends every second at x.775 s), and scans
    run to ``last_scan_s``."""
    servo = ServoModel(np.random.default_rng(3))
    times_s, raw, _ = servo.readings(0.0, readings_end_s, np.random.default_rng(4))
    track = EncoderTrack(keep_s=0.0)
    track.append(np.round(times_s * NS).astype(np.int64), raw)
    assembler = SweepAssembler(track, lg.T_BASE_LASER_MOUNT, config)
    stamps = np.arange(NS // 10, int(last_scan_s * NS), SCAN_PERIOD_NS)
    complete = [s for t in stamps for s in assembler.add_scan(Scan(int(t), np.full(1081, 5.0)))]
    return complete, assembler.flush()


def test_the_partial_last_sweep_is_emitted_up_to_the_last_covered_scan() -> None:
    complete, flushed = _assemble(5.8, RegistrationConfig())  # half a second past the readings
    assert [s.index for s in complete] == [0, 1, 2, 3, 4]
    assert [s.index for s in flushed] == [5]
    last = flushed[0]
    assert 0.25 <= last.half_turn_fraction < 0.75
    assert complete[-1].t1_ns < last.t0_ns
    # Up to the last scan the readings cover: the later ones have no angle and are dropped.
    last_scan_ns = last.t0_ns + int(last.beam_dt_ns[-1, 0])
    end_ns = int(READINGS_END_S * NS)
    assert end_ns - 3 * SCAN_PERIOD_NS < last_scan_ns < end_ns
    assert np.all(np.isfinite(last.theta_rad))


def test_scans_waiting_for_readings_can_complete_a_sweep_at_the_end() -> None:
    """Readings end just past a half turn: the scan after it, still waiting for a smoothing
    window of readings, completes that sweep in the flush (the one it starts is too short)."""
    complete, flushed = _assemble(5.0, RegistrationConfig(), readings_end_s=4.84)
    assert [s.index for s in complete] == [0, 1, 2, 3]
    assert [s.index for s in flushed] == [4]
    assert flushed[0].half_turn_fraction > 0.9


def test_a_partial_sweep_below_the_fraction_is_dropped() -> None:
    _, flushed = _assemble(5.8, RegistrationConfig())
    needed = flushed[-1].half_turn_fraction + 0.01
    _, dropped = _assemble(5.8, RegistrationConfig(min_last_sweep_fraction=needed))
    assert flushed and dropped == []


def test_flush_with_nothing_in_progress_emits_nothing() -> None:
    track = EncoderTrack(keep_s=0.0)
    assert SweepAssembler(track, lg.T_BASE_LASER_MOUNT, RegistrationConfig()).flush() == []
    with pytest.raises(ValueError):
        RegistrationConfig(min_last_sweep_fraction=1.5)
