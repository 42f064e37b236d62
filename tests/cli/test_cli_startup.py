"""The ``tam`` parser starts without loading the simulator."""

from __future__ import annotations

import subprocess
import sys


def test_building_the_parser_loads_neither_the_simulator_nor_scipy() -> None:
    code = (
        "import sys; from agent.cli.main import build_parser; build_parser(); "
        "print(sorted(m for m in sys.modules if m.startswith(('agent.sim', 'scipy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
