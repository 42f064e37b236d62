"""The ``tam`` parser starts without loading the simulator; the live agent runs one BLAS thread."""

from __future__ import annotations

import os
import subprocess
import sys

from agent.cli.main import BLAS_THREAD_VARIABLES


def test_building_the_parser_loads_neither_the_simulator_nor_scipy() -> None:
    code = (
        "import sys; from agent.cli.main import build_parser; build_parser(); "
        "print(sorted(m for m in sys.modules if m.startswith(('agent.sim', 'scipy', 'numpy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_agent_runs_its_numerics_on_one_blas_thread() -> None:
    """The live agent shares a drone's cores with its drivers: no BLAS thread pool of its own
    (the variables must be set before numpy loads, which the parser never does)."""
    code = (
        'import importlib, os, sys\nm = importlib.import_module("agent.cli.main")\n'
        "m.commands.agent = lambda args: print(os.environ.get('OPENBLAS_NUM_THREADS')) or 0\n"
        "sys.exit(m.main(['agent', '--sim']))"
    )
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env)  # fmt: skip
    assert out.stdout.strip() == "1"
