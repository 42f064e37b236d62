from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest


def run_tam(*args: str, timeout_s: float = 600.0) -> subprocess.CompletedProcess[str]:
    """Run the installed ``tam`` console script exactly as a user would."""
    tam = shutil.which("tam")
    command = [tam] if tam else [sys.executable, "-m", "agent.cli"]
    return subprocess.run(
        [*command, *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


@pytest.fixture(scope="session")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s simulated orbit log, written once per test session through ``tam sim``."""
    out = tmp_path_factory.mktemp("logs") / "orbit6.mcap"
    done = run_tam(
        "sim", "--scenario", "orbit", "--duration", "6", "--seed", "1", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    return out
