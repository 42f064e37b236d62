"""Benchmark: whether the odometry's gyro feature pays, with and without, on unseen seeds.

The odometry's gyro feature (``/imu/data``) is the heading blend (``matching.gyro_heading_weight``;
with a drone profile the weight follows from its FC heading walk and gyro noise,
:mod:`agent.profile.derive`); off is exactly what a drone without an IMU flies. (A first-sweep
yaw from the gyro was measured with it and did not pay: ``bench/results/gyro-features.md``.)

For every scenario and seed a raw log is simulated once (``tam sim``'s writer, into a temporary
folder) and run through ``tam process``'s pipeline (:func:`agent.offline.process.process_log`)
twice, with the configuration the log's recorded profile implies
(:func:`agent.offline.setup.log_setup`) and each feature switched off in turn: all on (that
configuration as it is) and heading blend off. Per run:

- APE RMSE of the corrected trajectory against the log's ground truth, associated as ``tam eval``
  does, with **no** alignment (the error an operator gets: the frame's own error included);
- the frame's heading error (yaw of ``R_est · R_trueᵀ`` about odom z) at the first sweep's knot,
  and its RMS over the flight from that knot on;
- photo tags as ``bench/tagging.py`` makes them (an exposure every second after the first 5 s, at
  a random phase between 50 Hz poses, :func:`shared.tagging.tag_image` with the profile's camera
  mount) against the simulator's exact camera pose: RMSE and worst tag per seed, and on how many
  seeds every tag is within 3 cm;
- median CPU ms of one sweep's odometry.

Seeds 100–109 by default: a report set no gyro setting was ever tuned on (development used
0–31). Paired differences (feature on − off, per seed) cancel the seed-to-seed spread of the
flights; a feature pays when its paired improvement stands clear of their scatter (the table gives
the mean ± its standard error and on how many seeds the feature helped).

Sensor sets (``--variants``): ``default`` (the simulator's own FC and gyro) and ``fc3x-gyro2x``
(the FC's heading walk 3× and the gyro's white noise 2× the simulator's defaults), so that a
conclusion is not an artefact of the simulator's constants; the simulator writes its noise into
the log's profile, so the derived blend weight follows (0.75 and 0.87).

The process is pinned to one core (``--core``; registration then runs inline, same results) with
one BLAS thread, so ms per sweep are comparable and the benchmark takes one core of the machine.

Run: ``python bench/gyro.py [--duration 120] [--seeds 100 … 109] [--scenarios orbit sprint]
[--variants default fc3x-gyro2x] [--out bench/results/gyro.md]``
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from tagging import WARM_UP_S, _errors  # noqa: E402  # beside this script (python bench/gyro.py)

from agent.evaluation.association import MAX_DIFF_S, associate  # noqa: E402
from agent.evaluation.metrics import PoseErrors  # noqa: E402
from agent.odometry.config import TamConfig  # noqa: E402
from agent.offline.log_data import RawLogData, load_raw_log  # noqa: E402
from agent.offline.process import process_log  # noqa: E402
from agent.offline.setup import log_setup  # noqa: E402
from agent.profile import PROFILE_METADATA, camera_model, profile_record  # noqa: E402
from agent.profile.derive import merge  # noqa: E402
from agent.sim.flight_controller import FcNoise  # noqa: E402
from agent.sim.profile import simulator_profile  # noqa: E402
from agent.sim.runner import _simulate, scenario_by_name  # noqa: E402
from agent.sim.simulator import HangarSimulator  # noqa: E402
from shared import se3, tagging  # noqa: E402
from shared.timeutil import NS_PER_S  # noqa: E402

REPORT_SEEDS = tuple(range(100, 110))
"""Never used to tune anything (development and earlier benchmarks used seeds 0–31)."""
POSE_DECIMATION = 2
"""RO-rate (100 Hz) corrected poses → the 50 Hz pose stream photos are tagged against."""
EXPOSURE_EVERY_S = 1.0
TAG_TARGET_M = 0.03
"""Every tag within 3 cm of the truth: the issue's tagging target."""

VARIANTS: dict[str, FcNoise] = {
    "default": FcNoise(),
    "fc3x-gyro2x": dataclasses.replace(
        FcNoise(),
        yaw_walk_rad_per_sqrt_s=3.0 * FcNoise().yaw_walk_rad_per_sqrt_s,
        gyro_white_rad_s=2.0 * FcNoise().gyro_white_rad_s,
    ),
}
"""Sensor sets: the simulator's own, and an FC whose heading walks 3× as fast with a gyro twice
as noisy (the profile's derived blend weight 0.75 → 0.87)."""

ALL_ON = "heading blend on"
BLEND_OFF = "heading blend off (no IMU)"
CONFIGS: dict[str, dict[str, Any]] = {
    ALL_ON: {},
    BLEND_OFF: {"matching": {"gyro_heading_weight": 0.0}},
}
"""Overrides laid over the configuration the log's profile implies."""
PAIRS: tuple[tuple[str, str, str], ...] = (("heading blend", ALL_ON, BLEND_OFF),)
"""(feature, on, off): each feature's paired effect with the other one on and off."""


@dataclass
class Run:
    variant: str
    scenario: str
    seed: int
    config: str
    blend_weight: float
    ape_m: float
    ape_deg: float
    knot_yaw_deg: float
    """Signed heading error of the frame at the first sweep's knot."""
    flight_yaw_rms_deg: float
    tag_rmse_m: float
    tag_max_m: float
    tags: int
    ms_per_sweep: float
    warnings: int
    """Warnings the odometry logged (a gyro refused, a smoothing kept): 0 on a clean run."""


METRICS: tuple[tuple[str, str, Callable[[Run], float], float], ...] = (
    ("APE RMSE", "mm", lambda r: r.ape_m, 1e3),
    ("yaw at 1st knot (abs)", "m°", lambda r: abs(r.knot_yaw_deg), 1e3),
    ("yaw RMS, flight", "m°", lambda r: r.flight_yaw_rms_deg, 1e3),
    ("tag RMSE", "mm", lambda r: r.tag_rmse_m, 1e3),
    ("worst tag", "mm", lambda r: r.tag_max_m, 1e3),
    ("CPU", "ms/sweep", lambda r: r.ms_per_sweep, 1.0),
)
"""(name, unit, value of a run, scale to the unit): what the tables compare."""


class _Counter(logging.Handler):
    """Counts the warnings the odometry logs during one run."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


def write_log(scenario: str, seed: int, duration_s: float, noise: FcNoise, out: Path) -> None:
    """A raw log as ``tam sim`` writes it, from a simulator with the FC figures ``noise`` (its
    profile records them, so ``tam process`` derives its settings from them)."""
    sim = HangarSimulator(scenario_by_name(scenario), seed, fc_noise=noise)
    profile = simulator_profile(sim)
    metadata = {
        PROFILE_METADATA: profile_record(profile),
        "simulation": {"scenario": scenario, "seed": str(seed), "duration_s": repr(duration_s)},
    }
    partial = out.with_name(out.name + ".partial")
    _simulate(sim, profile, duration_s, partial, metadata, {}, False)
    os.replace(partial, out)


def _world_yaw_deg(T_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    R_err = T_est[:, :3, :3] @ np.transpose(R_true, (0, 2, 1))
    return np.asarray(np.degrees(Rotation.from_matrix(R_err).as_rotvec()[:, 2]))


def measure(
    data: RawLogData,
    config: TamConfig,
    sim: HangarSimulator,
    T_base_camera: np.ndarray,
    exposures_ns: np.ndarray,
) -> dict[str, float]:
    """One ``process_log`` run and its numbers (see the module docstring)."""
    counter = _Counter()
    odometry_logger = logging.getLogger("agent.odometry")
    odometry_logger.addHandler(counter)
    try:
        result = process_log(data, config)
    finally:
        odometry_logger.removeHandler(counter)
    est = result.trajectory
    gt = data.ground_truth
    match = associate(gt.stamps_ns, est.stamps_ns, MAX_DIFF_S)
    ape = PoseErrors.of(se3.relative(gt.T[match.gt_idx], est.T[match.est_idx]))

    knot_ns = result.sweeps[0].correction.t1_ns
    after = est.stamps_ns >= knot_ns
    _, R_true = sim.trajectory.poses((est.stamps_ns[after] - sim.start_ns) / NS_PER_S)
    yaw_deg = _world_yaw_deg(est.T[after], R_true)

    stamps, T = est.stamps_ns[::POSE_DECIMATION], est.T[::POSE_DECIMATION]
    position, R = sim.trajectory.poses((exposures_ns - sim.start_ns) / NS_PER_S)
    truth = se3.compose(se3.from_rotation_translation(R, position), T_base_camera)
    tags = [tagging.tag_image(stamps, T, int(e), T_base_camera) for e in exposures_ns]
    tag_pos_m, _, n_tags = _errors(tags, truth)
    return {
        "blend_weight": config.matching.gyro_heading_weight,
        "ape_m": ape.translation_m.rmse,
        "ape_deg": ape.rotation_deg.rmse,
        "knot_yaw_deg": float(yaw_deg[0]),
        "flight_yaw_rms_deg": float(np.sqrt(np.mean(yaw_deg**2))),
        "tag_rmse_m": float(np.sqrt(np.mean(tag_pos_m**2))),
        "tag_max_m": float(tag_pos_m.max()),
        "tags": n_tags,
        "ms_per_sweep": result.ms_per_sweep,
        "warnings": counter.count,
    }


def run_log(variant: str, scenario: str, seed: int, duration_s: float, logs: Path) -> list[Run]:
    """Simulate (or reuse) one log and run the four configurations over it."""
    noise = VARIANTS[variant]
    raw = logs / f"{variant}-{scenario}-{seed}-{duration_s:g}s.mcap"
    if not raw.exists():
        started = time.perf_counter()
        write_log(scenario, seed, duration_s, noise, raw)
        print(f"  simulated {raw.name} in {time.perf_counter() - started:.0f} s", file=sys.stderr)
    data = load_raw_log(raw)
    setup = log_setup(data)
    assert setup.profile is not None  # the simulator records its own profile
    cam = camera_model(setup.profile)
    assert cam is not None
    T_base_camera = cam[1]
    sim = HangarSimulator(scenario_by_name(scenario), seed, fc_noise=noise)
    first = int(data.ro.stamps_ns[0]) + round(WARM_UP_S * NS_PER_S)
    last = int(data.ro.stamps_ns[-1])
    exposures = np.arange(first, last, round(EXPOSURE_EVERY_S * NS_PER_S), dtype=np.int64)
    exposures += np.random.default_rng(seed).integers(0, 20_000_000, exposures.size)
    base = setup.config.model_dump()
    runs = []
    for name, overrides in CONFIGS.items():
        config = TamConfig.model_validate(merge(base, overrides))
        started = time.perf_counter()
        numbers = measure(setup.data, config, sim, T_base_camera, exposures)
        runs.append(Run(variant, scenario, seed, name, **numbers))  # type: ignore[arg-type]
        print(
            f"  {variant} {scenario} {seed} {name}: APE {numbers['ape_m'] * 1e3:.1f} mm, "
            f"knot yaw {numbers['knot_yaw_deg'] * 1e3:+.1f} m°, worst tag "
            f"{numbers['tag_max_m'] * 1e3:.1f} mm ({time.perf_counter() - started:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    return runs


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _paired(on: list[float], off: list[float]) -> tuple[float, float, float, int]:
    """Median and mean of ``on − off``, the mean's standard error, seeds where on < off."""
    d = np.asarray(on) - np.asarray(off)
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else float("nan")
    return float(np.median(d)), float(d.mean()), se, int(np.sum(d < 0))


SUMMARY_METRICS = (METRICS[0], METRICS[2], METRICS[4])
"""APE, the flight's heading and the worst tag: what the pooled summary compares."""


def _sign_test_p(helped: int, n: int) -> float:
    """Two-sided sign test: the chance of a split at least this uneven if on and off were alike."""
    k = min(helped, n - helped)
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


def summary(runs: list[Run]) -> list[str]:
    """Each feature's paired effect pooled over every sensor set, scenario and seed, and per
    group (mean ± standard error, seeds where it helped)."""
    groups = list(dict.fromkeys((r.variant, r.scenario) for r in runs))
    by = {(r.variant, r.scenario, r.config, r.seed): r for r in runs}
    out = [
        "## Summary: paired differences on − off (negative: the feature helps)",
        "",
        "Pooled over every sensor set, scenario and seed: mean ± standard error, pairs where the "
        "feature helped, and the two-sided sign test's p (the chance of so uneven a split if "
        "the feature made no difference); then each group's mean ± standard error (helped).",
        "",
        "| feature (on vs off) | metric | pooled | "
        + " | ".join(f"{scenario} `{variant}`" for variant, scenario in groups)
        + " |",
        "|---|---|---|" + "---|" * len(groups),
    ]
    for feature, on, off in PAIRS:
        for name, unit, f, k in SUMMARY_METRICS:
            pooled: list[float] = []
            cells = []
            for variant, scenario in groups:
                seeds = sorted(
                    {r.seed for r in runs if (r.variant, r.scenario) == (variant, scenario)}
                )
                d = np.array(
                    [
                        (f(by[(variant, scenario, on, s)]) - f(by[(variant, scenario, off, s)])) * k
                        for s in seeds
                    ]
                )
                pooled.extend(d)
                se = d.std(ddof=1) / math.sqrt(d.size) if d.size > 1 else math.nan
                cells.append(f"{d.mean():+.1f} ± {se:.1f} ({int(np.sum(d < 0))}/{d.size})")
            p = np.asarray(pooled)
            helped = int(np.sum(p < 0))
            se = p.std(ddof=1) / math.sqrt(p.size) if p.size > 1 else math.nan
            sign_p = _sign_test_p(helped, p.size)
            head = f"{p.mean():+.1f} ± {se:.1f} ({helped}/{p.size}, p {sign_p:.2g})"
            out.append(f"| {feature} | {name} {unit} | {head} | " + " | ".join(cells) + " |")
    return [*out, ""]


def tables(runs: list[Run]) -> list[str]:
    """Per sensor set and scenario: medians per configuration, paired differences per feature
    (medians and mean ± standard error), and each seed's paired differences."""
    out: list[str] = []
    groups = dict.fromkeys((r.variant, r.scenario) for r in runs)
    for variant, scenario in groups:
        sel = [r for r in runs if (r.variant, r.scenario) == (variant, scenario)]
        seeds = sorted({r.seed for r in sel})
        by = {(r.config, r.seed): r for r in sel}
        weight = by[(ALL_ON, seeds[0])].blend_weight
        out += [
            f"### {scenario}, sensors `{variant}` (derived blend weight {weight:.3f}), "
            f"{len(seeds)} seeds {seeds[0]}–{seeds[-1]}",
            "",
            "Medians over seeds:",
            "",
            "| configuration | "
            + " | ".join(f"{n} {u}" for n, u, _, _ in METRICS)
            + f" | seeds with every tag ≤ {TAG_TARGET_M * 100:.0f} cm | odometry warnings |",
            "|---|" + "---|" * (len(METRICS) + 2),
        ]
        for config in CONFIGS:
            rs = [by[(config, s)] for s in seeds]
            cells = [f"{_median([f(r) * k for r in rs]):.2f}" for _, _, f, k in METRICS]
            passing = sum(r.tag_max_m <= TAG_TARGET_M for r in rs)
            warnings = sum(r.warnings for r in rs)
            out.append(f"| {config} | " + " | ".join(cells) + f" | {passing} | {warnings} |")
        out += [
            "",
            "Paired differences, on − off (negative: the feature helps): median / mean ± "
            "standard error of the mean / seeds where it helped; the last row is the seed-to-seed "
            "spread (standard deviation over seeds, all on) for scale:",
            "",
            "| feature (on vs off) | "
            + " | ".join(f"{n} {u}" for n, u, _, _ in METRICS)
            + " | yaw at 1st knot, signed shift m° (mean ± SE / seeds > 0) |",
            "|---|" + "---|" * (len(METRICS) + 1),
        ]
        for feature, on, off in PAIRS:
            cells = []
            for _, _, f, k in METRICS:
                med, mean, se, helped = _paired(
                    [f(by[(on, s)]) * k for s in seeds], [f(by[(off, s)]) * k for s in seeds]
                )
                cells.append(f"{med:+.2f} / {mean:+.2f} ± {se:.2f} / {helped}")
            shift = np.array([by[(on, s)].knot_yaw_deg - by[(off, s)].knot_yaw_deg for s in seeds])
            shift_se = shift.std(ddof=1) / math.sqrt(shift.size) if shift.size > 1 else math.nan
            cells.append(
                f"{shift.mean() * 1e3:+.1f} ± {shift_se * 1e3:.1f} / {int(np.sum(shift > 0))}"
            )
            out.append(f"| {feature} | " + " | ".join(cells) + " |")
        spread = [
            f"{np.std([f(by[(ALL_ON, s)]) * k for s in seeds], ddof=1):.2f}"
            if len(seeds) > 1
            else "nan"
            for _, _, f, k in METRICS
        ]
        out += ["| seed-to-seed σ (all on) | " + " | ".join(spread) + " | |", ""]
        out += [
            "Per seed, on − off (" + ", ".join(f"{n} {u}" for n, u, _, _ in METRICS) + "):",
            "",
            "| seed | " + " | ".join(feature for feature, _, _ in PAIRS) + " |",
            "|---|" + "---|" * len(PAIRS),
        ]
        for s in seeds:
            cells = []
            for _, on, off in PAIRS:
                d = [(f(by[(on, s)]) - f(by[(off, s)])) * k for _, _, f, k in METRICS]
                cells.append(" ".join(f"{x:+.1f}" for x in d))
            out.append(f"| {s} | " + " | ".join(cells) + " |")
        out += [
            "",
            "Per seed and configuration (APE mm, signed yaw at the first knot m°, yaw RMS m°, "
            "tag RMSE mm, worst tag mm, ms/sweep):",
            "",
            "| seed | " + " | ".join(CONFIGS) + " |",
            "|---|" + "---|" * len(CONFIGS),
        ]
        for s in seeds:
            cells = []
            for config in CONFIGS:
                r = by[(config, s)]
                cells.append(
                    f"{r.ape_m * 1e3:.1f} {r.knot_yaw_deg * 1e3:+.1f} "
                    f"{r.flight_yaw_rms_deg * 1e3:.1f} {r.tag_rmse_m * 1e3:.1f} "
                    f"{r.tag_max_m * 1e3:.1f} {r.ms_per_sweep:.0f}"
                )
            out.append(f"| {s} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def _output(*command: str) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMP_")}  # nproc reads them
    try:
        run = subprocess.run(command, capture_output=True, text=True, check=True, env=env)
        return run.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_facts() -> dict[str, str]:
    """Date, machine and code the run starts with (the modules are loaded then)."""
    dirty = _output("git", "status", "--porcelain", "--untracked-files=no")
    return {
        "date": datetime.date.today().isoformat(),
        "uname": _output("uname", "-a"),
        "nproc": _output("nproc"),
        "git": _output("git", "rev-parse", "--short", "HEAD")
        + (" with uncommitted changes in the working tree" if dirty else ""),
    }


def report(runs: list[Run], record: dict[str, Any]) -> str:
    """The results file: facts of the run (``record``), what was measured, the tables."""
    seeds = sorted({r.seed for r in runs})
    scenarios = list(dict.fromkeys(r.scenario for r in runs))
    facts = record["facts"]
    return "\n".join(
        [
            "# Gyro features: each with and without (python bench/gyro.py)",
            "",
            f"Date {facts['date']}; machine `{facts['uname']}`, nproc {facts['nproc']}, load "
            f"average at the end {record['load_end']:.1f}; code: git {facts['git']} at the "
            "start of the run.",
            "",
            f"Command: `{record['command']}` ({record['elapsed_s'] / 60:.0f} min, "
            f"{record['cpu']}).",
            "",
            f"{record['duration_s']:.0f} s flights, scenarios {', '.join(scenarios)}, seeds "
            f"{', '.join(map(str, seeds))} (a report set: no setting was tuned on them). Each "
            "log simulated once and processed by `tam process`'s pipeline in the configuration "
            "the log's profile implies and with the heading blend off "
            "(`matching.gyro_heading_weight: 0`, what a drone without an IMU flies). APE: no "
            "alignment, against the log's ground truth. Yaw: the frame's heading "
            "error about odom z at the first sweep's knot, and its RMS from there on. Tags: an "
            f"exposure every {EXPOSURE_EVERY_S:g} s after {WARM_UP_S:g} s, camera pose against "
            "the simulator's, no alignment. CPU: median ms of one sweep's odometry.",
            "",
            "Sensor sets: `default` = the simulator's FC (heading walk 0.02°/√s) and gyro "
            "(0.0115°/√s); `fc3x-gyro2x` = heading walk 3× (0.06°/√s), gyro white noise 2× "
            "(0.023°/√s). The blend weight is derived from the log's profile.",
            "",
            *summary(runs),
            *tables(runs),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(REPORT_SEEDS))
    parser.add_argument("--scenarios", nargs="+", default=["orbit", "sprint"])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--core", type=int, default=0, help="CPU core to pin to (-1: no pinning)")
    parser.add_argument("--logs", type=Path, help="keep (and reuse) the logs here (default: temp)")
    parser.add_argument("--rows", type=Path, help="also write every run's numbers here (JSON)")
    parser.add_argument("--from-rows", type=Path, help="only re-render the tables of a --rows")
    parser.add_argument("--out", type=Path, default=Path("bench/results/gyro.md"))
    args = parser.parse_args(argv)
    command = "python " + shlex.join(sys.argv)
    if args.from_rows is not None:
        record = json.loads(args.from_rows.read_text())
        runs = [Run(**r) for r in record["runs"]]
    else:
        cpu = f"pinned to core {args.core}" if args.core >= 0 else "not pinned"
        record = {
            "command": command,
            "cpu": cpu,
            "duration_s": args.duration,
            "facts": run_facts(),
            "runs": [],
        }
        if args.core >= 0 and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {args.core})
        started = time.perf_counter()
        runs = []
        with tempfile.TemporaryDirectory() as tmp:
            logs = args.logs or Path(tmp)
            logs.mkdir(parents=True, exist_ok=True)
            for variant in args.variants:
                for scenario in args.scenarios:
                    for seed in args.seeds:
                        runs.extend(run_log(variant, scenario, seed, args.duration, logs))
                        record["runs"] = [dataclasses.asdict(r) for r in runs]
                        record["elapsed_s"] = time.perf_counter() - started
                        record["load_end"] = os.getloadavg()[0]
                        if args.rows is not None:
                            args.rows.write_text(json.dumps(record))
    text = report(runs, record)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
