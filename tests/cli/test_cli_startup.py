"""The ``tam`` parser starts without loading the simulator, and its defaults match it."""

from __future__ import annotations

import subprocess
import sys

from agent.cli.main import DRIVER_ZERO_ANGLE_RAD, build_parser
from agent.sim.scenarios import DEFAULT_ZERO_ANGLE_RAD


def test_driver_zero_angle_default_is_the_emulators() -> None:
    assert DRIVER_ZERO_ANGLE_RAD == DEFAULT_ZERO_ANGLE_RAD
    args = build_parser().parse_args(["agent", "--lidar", "a", "--motor", "b"])
    assert args.zero_angle == DEFAULT_ZERO_ANGLE_RAD


def test_building_the_parser_loads_neither_the_simulator_nor_scipy() -> None:
    code = (
        "import sys; from agent.cli.main import build_parser; build_parser(); "
        "print(sorted(m for m in sys.modules if m.startswith(('agent.sim', 'scipy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
