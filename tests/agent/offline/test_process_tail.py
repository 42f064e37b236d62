"""``tam process`` at the end of a log: the partial last sweep gets a knot of its own."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.odometry.config import TamConfig
from agent.offline.log_data import load_raw_log
from agent.offline.process import process_log
from agent.sim.runner import write_sim_log

NS = 1_000_000_000


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tail") / "orbit.mcap"
    write_sim_log("orbit", 8.5, 3, out, progress=False)  # ends ~0.7 s into a half turn
    return out


def test_the_last_partial_sweep_is_corrected_not_extrapolated(log_path: Path) -> None:
    data = load_raw_log(log_path)
    last_scan_ns = data.scans[-1].stamp_ns
    with_tail = process_log(data, TamConfig())
    dropped = process_log(
        data, TamConfig.model_validate({"registration": {"min_last_sweep_fraction": 1.0}})
    )
    assert len(with_tail.sweeps) == len(dropped.sweeps) + 1
    tail_knot_ns = with_tail.sweeps[-1].correction.t1_ns
    last_knot_ns = dropped.sweeps[-1].correction.t1_ns
    assert last_scan_ns - tail_knot_ns < 0.5 * NS < last_scan_ns - last_knot_ns
    # The sweeps before it are as they were (it is the last to be matched)...
    before = with_tail.trajectory.stamps_ns < last_knot_ns - NS
    np.testing.assert_allclose(
        with_tail.trajectory.T[before][:, :3, 3], dropped.trajectory.T[before][:, :3, 3], atol=2e-3
    )
    # ...and its poses are closer to the truth than the extrapolated ones.
    tail = with_tail.trajectory.stamps_ns > tail_knot_ns - NS // 4
    assert np.array_equal(data.ground_truth.stamps_ns, data.ro.stamps_ns)
    truth = data.ground_truth.T

    def error_m(T: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((T[tail, :3, 3] - truth[tail, :3, 3]) ** 2, axis=1))))

    assert error_m(with_tail.trajectory.T) < error_m(dropped.trajectory.T)
