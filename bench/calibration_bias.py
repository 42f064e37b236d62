"""Benchmark: is the zero-angle calibration honest whatever the FC's bias, and does the guided
manoeuvre reach 0.1°?

Every log has the true zero angle 0.3 rad and the scenario's default recorded in its
calibration metadata (≈ 15° off: the estimators start there), and the simulated FC's velocity
bias scaled by 0.25, 1 or 4. The motion method runs with its default broad prior
(:class:`agent.calibration.FcBiasPrior`), and the 4× orbits once more with a prior that calls the
FC nominal (a profile that is wrong about its FC).

- orbit: 60 s orbits around the aircraft; pass when |error| ≤ 3σ (honesty).
- manoeuvre: the ``calibration`` scenario (72 s); pass when |error| ≤ 0.1° and 2σ ≤ 0.1° and
  |error| ≤ 3σ.
- progress: :func:`agent.calibration.manoeuvre_progress` on the last ≤ 120 s of each
  manoeuvre's FC poses, once per second of flight: its time (the agent calls it every second)
  and its final prediction against the estimate's σ.

Logs are written once into ``--logs`` and reused. Development tuned on seeds 101–110 (orbits)
and 101–103, 201–204 (manoeuvres); report on seeds those did not touch (default 1–10).

Run: ``python bench/calibration_bias.py [--seeds 1 2 …] [--logs DIR]
[--out bench/results/calibration-bias.md]`` (one process, single-threaded BLAS).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # small matrices: threads only contend
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import math
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.calibration import (
    CalibrationError,
    FcBiasPrior,
    estimate_motion,
    manoeuvre_progress,
)
from agent.calibration.manoeuvre import MAX_HISTORY_S
from agent.offline.log_data import PoseSeries, load_raw_log
from agent.sim.flight_controller import FcNoise
from agent.sim.runner import write_sim_log
from agent.sim.scenarios import DEFAULT_ZERO_ANGLE_RAD

TRUE_RAD = 0.3
BIAS_SCALES = (0.25, 1.0, 4.0)
DURATION_S = {"orbit": 60.0, "calibration": 72.0}
TARGET_DEG = 0.1
NOMINAL = FcNoise()
NOMINAL_PRIOR = FcBiasPrior(NOMINAL.velocity_bias_m_s, NOMINAL.velocity_bias_time_constant_s)


@dataclass
class Row:
    matrix: str
    seed: int
    scale: float
    error_deg: float
    sigma_deg: float
    runs: int
    seconds: float
    predicted_deg: float = math.nan

    @property
    def z(self) -> float:
        return abs(self.error_deg) / self.sigma_deg if self.sigma_deg > 0 else math.inf

    @property
    def passed(self) -> bool:
        if not math.isfinite(self.sigma_deg):
            return False
        honest = self.z <= 3.0
        if self.matrix == "manoeuvre":
            return honest and abs(self.error_deg) <= TARGET_DEG and 2 * self.sigma_deg <= TARGET_DEG
        return honest


def log_path(folder: Path, scenario: str, seed: int, scale: float) -> Path:
    out = folder / f"{scenario}-s{seed}-b{scale:g}.mcap"
    if not out.exists():
        write_sim_log(scenario, DURATION_S[scenario], seed, out, progress=False,
                      zero_angle_true_rad=TRUE_RAD, zero_angle_recorded_rad=DEFAULT_ZERO_ANGLE_RAD,
                      fc_velocity_bias_scale=scale)  # fmt: skip
    return out


def progress_timing(
    ro: PoseSeries, prior: FcBiasPrior, T_mount: np.ndarray
) -> tuple[list[float], float]:
    """ms per call of manoeuvre_progress once per second of flight, and the last prediction."""
    times, sigma = [], math.inf
    window_ns = round(MAX_HISTORY_S * 1e9)
    for end in range(int(ro.stamps_ns[0]) + 10**9, int(ro.stamps_ns[-1]) + 1, 10**9):
        keep = (ro.stamps_ns <= end) & (ro.stamps_ns >= end - window_ns)
        t = time.perf_counter()
        sigma = manoeuvre_progress(PoseSeries(ro.stamps_ns[keep], ro.T[keep]), fc_prior=prior,
                                   T_base_mount=T_mount).predicted_sigma_rad  # fmt: skip
        times.append(1000 * (time.perf_counter() - t))
    return times, sigma


def run(matrix: str, path: Path, seed: int, scale: float, prior: FcBiasPrior | None,
        timings: list[float]) -> Row:  # fmt: skip
    data = load_raw_log(path, ground_truth=False)
    runs = 0

    def count(_msg: str) -> None:
        nonlocal runs
        runs += 1

    t = time.perf_counter()
    try:
        est = estimate_motion(data, progress=count, fc_prior=prior)
        error, sigma = math.degrees(est.zero_angle_rad - TRUE_RAD), math.degrees(est.sigma_rad)
    except CalibrationError as exc:
        print(f"  {matrix} seed {seed} ×{scale:g}: {exc}", flush=True)
        error, sigma = math.nan, math.inf
    row = Row(matrix, seed, scale, error, sigma, runs, time.perf_counter() - t)
    if matrix == "manoeuvre":
        profile = FcBiasPrior(NOMINAL.velocity_bias_m_s * scale,
                              NOMINAL.velocity_bias_time_constant_s)  # fmt: skip
        ms, predicted = progress_timing(data.ro, profile, data.T_base_mount)
        timings.extend(ms)
        row.predicted_deg = math.degrees(predicted)
    return row


def table(rows: list[Row], timings: list[float], command: str, seeds: list[int]) -> str:
    uname = subprocess.run(["uname", "-a"], capture_output=True, text=True, check=False).stdout
    nproc = os.cpu_count()
    recorded_deg, off_deg = map(
        math.degrees, (DEFAULT_ZERO_ANGLE_RAD, TRUE_RAD - DEFAULT_ZERO_ANGLE_RAD)
    )
    lines = [
        "# Zero-angle calibration across FC velocity-bias levels",
        "",
        f"{datetime.date.today().isoformat()} · `{uname.strip()}` · nproc {nproc} · "
        f"command: `{command}`",
        "",
        f"True zero angle {TRUE_RAD} rad, log recorded at {recorded_deg:.2f}° (≈ {off_deg:.0f}° "
        "off: the estimators start there); the simulated FC's velocity bias ×0.25, ×1, ×4 "
        f"(σ {NOMINAL.velocity_bias_m_s} m/s, τ {NOMINAL.velocity_bias_time_constant_s:g} s at "
        f"×1). Report seeds {seeds} (development tuned on 101–110 and 201–204). Motion method "
        f"with the default broad prior ({FcBiasPrior().sigma_m_s} m/s, {FcBiasPrior().time_s:g} "
        "s) unless the matrix says "
        "'nominal prior' (centred on the ×1 FC while the FC is ×4).",
        "",
        "| matrix | seed | FC bias | error ° | σ ° | \\|error\\|/σ | pass | odometry runs | s |"
        " predicted σ ° |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        pred = "" if math.isnan(r.predicted_deg) else f"{r.predicted_deg:.4f}"
        lines.append(
            f"| {r.matrix} | {r.seed} | ×{r.scale:g} | {r.error_deg:+.4f} | {r.sigma_deg:.4f} "
            f"| {r.z:.2f} | {'yes' if r.passed else 'NO'} | {r.runs} | {r.seconds:.0f} | {pred} |"
        )
    lines += ["", "| matrix | FC bias | pass | max \\|error\\| ° | max σ ° | max \\|error\\|/σ "
              "| rms \\|error\\|/σ |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for matrix in dict.fromkeys(r.matrix for r in rows):
        for scale in BIAS_SCALES:
            sel = [r for r in rows if r.matrix == matrix and r.scale == scale]
            if not sel:
                continue
            z = np.array([r.z for r in sel])
            lines.append(
                f"| {matrix} | ×{scale:g} | {sum(r.passed for r in sel)}/{len(sel)} "
                f"| {max(abs(r.error_deg) for r in sel):.4f} | {max(r.sigma_deg for r in sel):.4f} "
                f"| {z.max():.2f} | {np.sqrt(np.mean(z**2)):.2f} |"
            )
    if timings:
        t = np.array(timings)
        lines += ["", f"manoeuvre_progress on ≤ {MAX_HISTORY_S:g} s of FC poses, once per second "
                  f"of each manoeuvre ({t.size} calls): median {np.median(t):.1f} ms, p95 "
                  f"{np.percentile(t, 95):.1f} ms, max {t.max():.1f} ms"]  # fmt: skip
    manoeuvres = [r for r in rows if r.matrix == "manoeuvre" and math.isfinite(r.sigma_deg)]
    if manoeuvres:
        ratio = np.array([r.predicted_deg / r.sigma_deg for r in manoeuvres])
        lines.append(
            f"predicted σ (FC poses, the FC's own bias figures) over the estimate's σ: median "
            f"{np.median(ratio):.2f}, range {ratio.min():.2f}–{ratio.max():.2f}"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    parser.add_argument("--scales", type=float, nargs="+", default=list(BIAS_SCALES))
    parser.add_argument("--logs", type=Path, default=Path("/tmp/tam-bench-calibration-logs"))
    parser.add_argument("--out", type=Path, help="also write the table here (markdown)")
    parser.add_argument("--matrices", nargs="+", default=["orbit", "manoeuvre", "nominal"],
                        choices=["orbit", "manoeuvre", "nominal"])  # fmt: skip
    args = parser.parse_args()
    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    args.logs.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    timings: list[float] = []
    plan = []
    for matrix in args.matrices:
        scales = [4.0] if matrix == "nominal" else args.scales
        for scale in scales:
            for seed in args.seeds:
                plan.append((matrix, seed, scale))
    for matrix, seed, scale in plan:
        scenario = "calibration" if matrix == "manoeuvre" else "orbit"
        path = log_path(args.logs, scenario, seed, scale)
        prior = NOMINAL_PRIOR if matrix == "nominal" else None
        name = "orbit, nominal prior" if matrix == "nominal" else matrix
        row = run(name, path, seed, scale, prior, timings)
        rows.append(row)
        print(row, flush=True)
    text = table(rows, timings, command, args.seeds)
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
