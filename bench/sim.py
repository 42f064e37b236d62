"""Benchmark: simulator speed as a real-time factor, alone and through ``tam sim`` (MCAP writing).

Run: ``python bench/sim.py [--duration S] [--scenario NAME]``. Pin to one core for the
"one core" number: ``taskset -c 0 python bench/sim.py``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from agent.sim.runner import scenario_by_name, write_sim_log
from agent.sim.simulator import HangarSimulator


def main(duration_s: float, scenario: str) -> None:
    sim = HangarSimulator(scenario_by_name(scenario), seed=1)
    started = time.perf_counter()
    events = sum(1 for _ in sim.events(duration_s))
    sim_only_s = time.perf_counter() - started
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        write_sim_log(scenario, duration_s, 1, Path(tmp) / "b.mcap", progress=False)
        full_s = time.perf_counter() - started
    print(f"{scenario}, {duration_s:g} s simulated, {events} sensor messages")
    print(f"{'stage':32s} {'wall s':>8s} {'x real time':>12s}")
    print(f"{'simulator alone':32s} {sim_only_s:8.2f} {duration_s / sim_only_s:12.1f}")
    print(f"{'tam sim (simulate + MCAP)':32s} {full_s:8.2f} {duration_s / full_s:12.1f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--scenario", default="orbit")
    args = parser.parse_args()
    main(args.duration, args.scenario)
