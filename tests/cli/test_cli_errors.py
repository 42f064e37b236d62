"""Bad input to every command gets one line on stderr, a non-zero exit and no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cli.conftest import run_tam


def _assert_one_line_error(done, *words: str) -> None:  # type: ignore[no-untyped-def]
    assert done.returncode != 0
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    for word in words:
        assert word in lines[0], lines[0]


def test_unknown_scenario(tmp_path: Path) -> None:
    done = run_tam("sim", "--scenario", "hover", "--duration", "1", "--out", str(tmp_path / "x"))
    _assert_one_line_error(done, "unknown scenario", "orbit")
    assert not (tmp_path / "x").exists() or (tmp_path / "x").stat().st_size == 0


@pytest.mark.parametrize("content", [None, b"", b"not an mcap at all" * 10])
def test_missing_empty_or_garbage_log(tmp_path: Path, content: bytes | None) -> None:
    raw = tmp_path / "raw.mcap"
    if content is not None:
        raw.write_bytes(content)
    for args in (
        ("dump", str(raw), "--gt-out", str(tmp_path / "gt.tum")),
        ("process", str(raw), "--out", str(tmp_path / "t.tum")),
    ):
        _assert_one_line_error(run_tam(*args), str(raw))


def test_truncated_log_still_dumps_its_prefix(short_log: Path, tmp_path: Path) -> None:
    data = short_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    done = run_tam("dump", str(cut), "--gt-out", str(tmp_path / "gt.tum"))
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    rows = [r for r in (tmp_path / "gt.tum").read_text().splitlines() if not r.startswith("#")]
    assert 100 < len(rows) < 600  # some, not all, of the 6 s at 100 Hz


def test_log_cut_inside_its_header(short_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(short_log.read_bytes()[:12])
    _assert_one_line_error(run_tam("dump", str(cut), "--gt-out", str(tmp_path / "g.tum")))


def test_malformed_tum_line(tmp_path: Path) -> None:
    good = "1767225600.0 0 0 0 0 0 0 1\n1767225601.0 1 0 0 0 0 0 1\n"
    (tmp_path / "gt.tum").write_text(good)
    (tmp_path / "est.tum").write_text(good + "1767225602.0 1 0 zero 0 0 0 1\n")
    done = run_tam("eval", "--gt", str(tmp_path / "gt.tum"), "--est", str(tmp_path / "est.tum"))
    _assert_one_line_error(done, "est.tum", "3")


def test_eval_rejects_non_positive_delta(tmp_path: Path) -> None:
    (tmp_path / "a.tum").write_text("1767225600.0 0 0 0 0 0 0 1\n")
    done = run_tam("eval", "--gt", str(tmp_path / "a.tum"), "--est", str(tmp_path / "a.tum"),
                   "--delta", "0")  # fmt: skip
    _assert_one_line_error(done, "--delta")


@pytest.mark.parametrize(
    "command", ["demo", "sim", "agent", "server", "process", "eval", "calibrate", "emulate", "dump"]
)
def test_every_command_has_help(command: str) -> None:
    done = run_tam(command, "--help")
    assert done.returncode == 0
    assert "usage: tam" in done.stdout
