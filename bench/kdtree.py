"""Benchmark: the odometry's nearest-neighbour searches, pykdtree (agent.odometry.nearest) vs
scipy's cKDTree, on the very target clouds and query points ``tam process`` asks about.

It simulates an orbit log, runs ``tam process``'s pipeline once while recording every plane
search (target cloud, query points) and every line search, then times building the tree and
querying it with both libraries on one pinned core (``OMP_NUM_THREADS=1``, affinity {0}), in
alternating repeats, and checks that both find the same neighbours.

Run: ``python bench/kdtree.py [--duration 30] [--repeats 5] [--out bench/results/kdtree.md]``
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from agent.odometry import correspondences, organized  # noqa: E402
from agent.odometry.config import TamConfig  # noqa: E402
from agent.odometry.correspondences import FloatArray, Geometry  # noqa: E402
from agent.odometry.nearest import NearestTree  # noqa: E402
from agent.offline.log_data import load_raw_log  # noqa: E402
from agent.offline.process import process_log  # noqa: E402
from agent.sim.runner import write_sim_log  # noqa: E402

Case = tuple[np.ndarray, np.ndarray, int, float]
"""Target points, query points, k, distance bound (m)."""


def record_searches(duration_s: float, seed: int) -> list[Case]:
    """Every nearest-neighbour search one ``tam process`` run of a simulated orbit makes."""
    cases: list[Case] = []
    plane_search = organized.OrganizedCloud.fit_planes
    line_search = correspondences.fit_lines

    def planes(
        self: organized.OrganizedCloud, query: FloatArray, k: int, max_distance_m: float
    ) -> Geometry:
        cases.append((self.points.copy(), query.copy(), 1, max_distance_m))
        return plane_search(self, query, k, max_distance_m)

    def lines(
        target: correspondences.TargetCloud, query: FloatArray, k: int, max_distance_m: float
    ) -> Geometry:
        cases.append((target.points.copy(), query.copy(), k, max_distance_m))
        return line_search(target, query, k, max_distance_m)

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.mcap"
        write_sim_log("orbit", duration_s, seed, raw, progress=False)
        organized.OrganizedCloud.fit_planes = planes  # type: ignore[method-assign]
        correspondences.fit_lines = lines
        try:
            process_log(load_raw_log(raw), TamConfig())
        finally:
            organized.OrganizedCloud.fit_planes = plane_search  # type: ignore[method-assign]
            correspondences.fit_lines = line_search
    return [c for c in cases if len(c[0]) >= c[2] and len(c[1])]


def _scipy(points: np.ndarray, query: np.ndarray, k: int, d: float) -> np.ndarray:
    return cKDTree(points, balanced_tree=False).query(query, k=k, distance_upper_bound=d)[1]


def _ours(points: np.ndarray, query: np.ndarray, k: int, d: float) -> np.ndarray:
    return NearestTree(points).query(query, k, d)[1]


def _cpu_ms(fn: Callable[..., Any], cases: list[Case]) -> float:
    start = time.process_time()
    for case in cases:
        fn(*case)
    return (time.process_time() - start) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="simulated orbit, s")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    cases = record_searches(args.duration, args.seed)
    same = all(np.array_equal(_scipy(*c), _ours(*c)) for c in cases)
    times: dict[str, list[float]] = {"cKDTree": [], "pykdtree": []}
    for _ in range(args.repeats):
        times["cKDTree"].append(_cpu_ms(_scipy, cases))
        times["pykdtree"].append(_cpu_ms(_ours, cases))
    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = [b / a for a, b in zip(times["cKDTree"], times["pykdtree"], strict=True)]
    queries = sum(len(c[1]) for c in cases)
    lines = [
        f"# Nearest-neighbour search: pykdtree vs cKDTree, {args.duration:.0f} s orbit "
        f"(seed {args.seed}), one pinned core (python bench/kdtree.py)",
        "",
        f"{len(cases)} searches (build + query) as `tam process` makes them, {queries} query "
        "points in all.",
        "",
        "| library | CPU ms for all searches (repeats, alternating) | median |",
        "|---|---|---|",
        *(f"| {k} | {', '.join(f'{t:.0f}' for t in v)} | {med[k]:.0f} |" for k, v in times.items()),
        "",
        f"pykdtree / cKDTree: median {statistics.median(ratios):.3f}x "
        f"(per repeat {', '.join(f'{r:.3f}' for r in ratios)}). "
        f"Same neighbours: {'yes' if same else 'NO'}.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
