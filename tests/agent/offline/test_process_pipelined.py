"""``process_log`` with registration on a second thread gives the serial result exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.odometry.config import TamConfig
from agent.offline import process as process_module
from agent.offline.log_data import load_raw_log
from agent.offline.process import process_log
from agent.sim.runner import write_sim_log


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pipelined") / "orbit.mcap"
    write_sim_log("orbit", 8.0, 3, out, progress=False)
    return out


def test_pipelined_equals_serial(log_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(process_module, "spare_core", lambda: True)  # even on a 1-core runner
    data = load_raw_log(log_path)
    serial = process_log(data, TamConfig(), pipelined=False)
    pipelined = process_log(data, TamConfig(), pipelined=True)
    assert len(serial.sweeps) == len(pipelined.sweeps) >= 6
    np.testing.assert_array_equal(serial.trajectory.T, pipelined.trajectory.T)
    assert all(np.isfinite(s.health.processing_cpu_ms) for s in pipelined.sweeps)
    assert np.isfinite(pipelined.ms_per_sweep) and pipelined.ms_per_sweep > 0
