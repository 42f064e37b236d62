"""``tam calibrate`` as a user runs it: estimate, change vs the log, JSON last line; bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.cli.conftest import run_tam

TRUE_RAD = 0.1
RECORDED_RAD = 0.0


@pytest.fixture(scope="module")
def wall_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cal") / "static.mcap"
    done = run_tam("sim", "--scenario", "static", "--duration", "6", "--seed", "2", "--out",
                   str(out), "--zero-angle-true", str(TRUE_RAD), "--zero-angle-recorded",
                   str(RECORDED_RAD), "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def test_calibrate_prints_estimate_change_and_json(wall_log: Path) -> None:
    done = run_tam("calibrate", str(wall_log))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    result = json.loads(lines[-1])
    assert set(result) == {"zero_angle_rad", "sigma_rad", "method"}
    assert result["method"] == "wall"
    # The hover's nose is square to the wall only as a pilot holds it (~1°): σ says so.
    assert abs(result["zero_angle_rad"] - TRUE_RAD) <= 3 * result["sigma_rad"]
    assert math.radians(0.9) < result["sigma_rad"] < math.radians(1.1)
    text = "\n".join(lines[:-1])
    assert "±" in text and "rad" in text and "°" in text
    change_deg = math.degrees(result["zero_angle_rad"] - RECORDED_RAD)  # ≈ 0.1 rad = 5.73°
    assert "change vs the log's calibration" in text and f"{change_deg:+.4f}°" in text
    assert "calibrating" in done.stderr  # progress goes to stderr


def test_wall_on_a_flight_is_a_one_line_error(short_log: Path) -> None:
    done = run_tam("calibrate", str(short_log), "--method", "wall")
    assert done.returncode == 2
    error = [line for line in done.stderr.splitlines() if "error" in line]
    assert len(error) == 1 and "standing still" in error[0]
    assert not done.stdout.strip().endswith("}")


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["/nonexistent/raw.mcap"], "not found"),
        (["{log}", "--method", "guess"], "invalid choice"),
    ],
)
def test_bad_input_exits_non_zero(wall_log: Path, args: list[str], word: str) -> None:
    done = run_tam("calibrate", *[a.replace("{log}", str(wall_log)) for a in args])
    assert done.returncode == 2
    assert word in done.stderr


def test_not_an_mcap(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    done = run_tam("calibrate", str(bad))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "error" in done.stderr


def _ape_origin(gt: Path, est: Path) -> float:
    report = run_tam("eval", "--gt", str(gt), "--est", str(est))
    line = next(x for x in report.stdout.splitlines() if x.startswith("APE (origin"))
    return float(line.split()[3])


def test_process_zero_angle_overrides_the_log(short_log: Path, tmp_path: Path) -> None:
    """``tam process --zero-angle`` uses the given value: 3° off the truth is visibly worse."""
    gt = tmp_path / "gt.tum"
    apes = {}
    for name, extra in (("log", []), ("off", ["--zero-angle", str(0.0375 + math.radians(3.0))])):
        out = tmp_path / f"{name}.tum"
        done = run_tam("process", str(short_log), "--out", str(out), "--gt-out", str(gt),
                       "--no-progress", *extra)  # fmt: skip
        assert done.returncode == 0, done.stderr
        apes[name] = _ape_origin(gt, out)
    assert apes["off"] > 2 * apes["log"]
    bad = run_tam("process", str(short_log), "--out", str(tmp_path / "x.tum"), "--zero-angle", "4")
    assert bad.returncode == 2 and "--zero-angle" in bad.stderr
