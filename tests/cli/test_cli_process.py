"""``tam process`` as a user runs it: trajectory out, configuration beside it, damaged logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.tum import parse_tum
from tests.cli.conftest import run_tam


def _poses(path: Path) -> tuple[np.ndarray, np.ndarray]:
    return parse_tum(path.read_text(), source=str(path))


def test_process_beats_ro_on_a_short_flight(short_log: Path, tmp_path: Path) -> None:
    out, gt, ro = tmp_path / "tam.tum", tmp_path / "gt.tum", tmp_path / "ro.tum"
    done = run_tam("process", str(short_log), "--out", str(out), "--gt-out", str(gt),
                   "--ro-out", str(ro), "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "ms per sweep" in done.stdout and "real time" in done.stdout
    assert (tmp_path / "tam.config.yaml").read_text().startswith("registration:")
    stamps, _ = _poses(out)
    gt_stamps, _ = _poses(gt)
    np.testing.assert_array_equal(stamps, gt_stamps)  # one pose per RO sample: 100 Hz
    rows = {}
    for name in ("tam", "ro"):
        report = run_tam("eval", "--gt", str(gt), "--est", str(tmp_path / f"{name}.tum"))
        line = next(x for x in report.stdout.splitlines() if x.startswith("APE (origin"))
        rows[name] = float(line.split()[3])
    assert rows["tam"] < rows["ro"] / 3


def test_truncated_log_gives_poses_up_to_the_damage(short_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = short_log.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "t.tum"
    done = run_tam("process", str(cut), "--out", str(out), "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert "warning" in done.stderr.lower()
    stamps, _ = _poses(out)
    span_s = (stamps[-1] - stamps[0]) / 1e9
    assert 2.0 < span_s < 5.0  # the readable prefix of a 6 s flight


def test_bad_config_is_one_line(tmp_path: Path, short_log: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("matching:\n  correspondence_rounds: many\n")
    done = run_tam("process", str(short_log), "--out", str(tmp_path / "t.tum"),
                   "--config", str(bad))  # fmt: skip
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "matching.correspondence_rounds" in done.stderr


def test_config_round_trips_through_yaml(tmp_path: Path, short_log: Path) -> None:
    printed = run_tam("process", "--print-config")
    assert printed.returncode == 0
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(printed.stdout.replace("enabled: true", "enabled: false"))
    out = tmp_path / "t.tum"
    done = run_tam("process", str(short_log), "--out", str(out), "--config", str(cfg),
                   "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "enabled: false" in (tmp_path / "t.config.yaml").read_text()


def test_corrupted_chunk_gives_poses_up_to_the_damage(short_log: Path, tmp_path: Path) -> None:
    data = bytearray(short_log.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4000] = bytes(b ^ 0x5A for b in data[middle : middle + 4000])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "t.tum"
    done = run_tam("process", str(bad), "--out", str(out), "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert "damaged" in done.stderr
    stamps, _ = _poses(out)
    assert 1.0 < (stamps[-1] - stamps[0]) / 1e9 < 5.5
