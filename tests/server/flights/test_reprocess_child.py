"""The reprocessing child on a flight long enough for hindsight leveling: its result line says by
how much the frame was re-leveled, and the trajectory it writes is ``tam process``'s, with the
drone profile the log recorded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.offline.log_data import load_raw_log
from agent.offline.process import process_log
from agent.offline.setup import log_setup
from agent.sim.runner import write_sim_log
from server.flights import reprocess_child
from shared.tum import parse_tum


def test_the_result_reports_the_releveling(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw, out = tmp_path / "orbit.mcap", tmp_path / "f.processed.tum"
    write_sim_log("orbit", 26.0, 10, raw, progress=False)  # 24 sweeps: enough to re-level
    assert reprocess_child.main([str(raw), str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    result = json.loads(next(line for line in lines if line.startswith("result "))[7:])
    setup = log_setup(load_raw_log(raw))  # the log's profile, as tam process uses it
    assert setup.profile is not None and result["configuration"] == setup.description
    expected = process_log(setup.data, setup.config)
    assert expected.releveled_deg is not None
    assert result["releveled_deg"] == pytest.approx(expected.releveled_deg)
    assert 0.0 < result["releveled_deg"] < 0.5
    stamps, T = parse_tum(out.read_text())
    np.testing.assert_array_equal(stamps, expected.trajectory.stamps_ns)
    np.testing.assert_allclose(T, expected.trajectory.T, atol=1e-6)
