"""Benchmark: the whole chain a pilot runs, from a mis-set drone to photo tags.

For each case the simulated drone *believes* a profile that differs from the simulator's truth
(its zero angle off by ±2°, its laser mount mis-measured by 1 cm and 0.5°), records it as a real
drone would (the log's profile, ``/tf_static`` and ``calibration``), and the operator then:

1. flies the guided calibration manoeuvre (the simulator's ``calibration`` scenario);
2. runs ``tam calibrate`` on that log (the motion method, with the log's profile);
3. flies an inspection orbit and runs ``tam process`` on it with the calibrated zero angle;
4. the photo tags (one exposure a second, the default camera) are compared with the truth.

Next to it, in the same run: the same orbit processed with the believed (uncalibrated) values,
and with the true values. The mount is not estimated by any calibration: its rows show what a
mis-measured mount costs, and that the zero-angle calibration does not hide it.

Run: ``python bench/chain.py [--seeds 200 201 202] [--out bench/results/chain.md]``
(report seeds the estimators were not tuned on).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.calibration import estimate_zero_angle
from agent.offline.log_data import load_raw_log
from agent.offline.process import process_log
from agent.offline.setup import log_setup
from agent.profile import DroneProfile, Transform
from agent.sim.profile import simulator_profile
from agent.sim.runner import write_sim_log
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared import camera, se3, tagging
from shared.timeutil import NS_PER_S

CALIBRATION_S = 75.0
"""The guided manoeuvre's length (about 70 s) and a little margin."""
ORBIT_S = 90.0
"""One loop of the orbit around the aircraft."""
EXPOSURE_EVERY_S = 1.0
WARM_UP_S = 5.0
ZERO_OFFSET_DEG = 2.0
MOUNT_OFFSET_M = (0.01, 0.0, 0.0)
"""1 cm along the nose: a tape-measure error."""
MOUNT_TILT_DEG = 0.5
"""0.5° of roll: the spin axis tilted sideways, which no zero angle can undo."""


@dataclass(frozen=True)
class Case:
    name: str
    zero_offset_deg: float = 0.0
    mount_off: bool = False


CASES = (
    Case("true values"),
    Case("zero angle +2°", +ZERO_OFFSET_DEG),
    Case("zero angle −2°", -ZERO_OFFSET_DEG),
    Case("mount 1 cm / 0.5° off", mount_off=True),
    Case("zero angle +2°, mount off", +ZERO_OFFSET_DEG, mount_off=True),
)


@dataclass
class Result:
    case: str
    seed: int
    zero_error_before_deg: float
    zero_error_after_deg: float
    sigma_deg: float
    tags: dict[str, tuple[float, float]]
    """Per stream: (RMSE, max) of the camera position (m)."""


def believed_profile(truth: DroneProfile, case: Case) -> DroneProfile:
    """What the mis-set drone believes in ``case``."""
    zero = truth.zero_angle.model_copy(
        update={"value_rad": truth.zero_angle.value_rad + math.radians(case.zero_offset_deg)}
    )
    mount = truth.laser_mount
    if case.mount_off:
        T = mount.matrix()
        roll = Transform(xyz_m=(0.0, 0.0, 0.0), rpy_deg=(MOUNT_TILT_DEG, 0.0, 0.0)).matrix()
        xyz = T[:3, 3] + np.asarray(MOUNT_OFFSET_M)
        mount = Transform.from_matrix(se3.from_rotation_translation(roll[:3, :3] @ T[:3, :3], xyz))
    return truth.model_copy(update={"zero_angle": zero, "laser_mount": mount})


def tag_errors(
    stamps_ns: np.ndarray, T_odom_base: np.ndarray, sim: HangarSimulator
) -> tuple[float, float]:
    """Camera-position RMSE and max (m) of tags every second against the simulator's truth."""
    T_base_camera = camera.camera_mount()
    first = int(stamps_ns[0]) + round(WARM_UP_S * NS_PER_S)
    exposures = np.arange(first, int(stamps_ns[-1]), round(EXPOSURE_EVERY_S * NS_PER_S))
    errors = []
    for e in exposures.tolist():
        tag = tagging.tag_image(stamps_ns, T_odom_base, int(e), T_base_camera)
        if tag.quality != tagging.INTERPOLATED or tag.T_odom_camera is None:
            continue
        position, R = sim.trajectory.poses(np.array([(e - sim.start_ns) / NS_PER_S]))
        true = se3.compose(se3.from_rotation_translation(R[0], position[0]), T_base_camera)
        errors.append(float(np.linalg.norm(tag.T_odom_camera[:3, 3] - true[:3, 3])))
    a = np.asarray(errors)
    return float(np.sqrt(np.mean(a**2))), float(a.max())


def run(case: Case, seed: int, workdir: Path) -> Result:
    truth = simulator_profile(HangarSimulator(SCENARIOS["orbit"], seed))
    belief = believed_profile(truth, case)
    slug = CASES.index(case)
    cal_log = workdir / f"cal-{seed}-{slug}.mcap"
    orbit_log = workdir / f"orbit-{seed}-{slug}.mcap"
    write_sim_log("calibration", CALIBRATION_S, seed, cal_log, progress=False,
                  recorded_profile=belief)  # fmt: skip
    write_sim_log("orbit", ORBIT_S, seed, orbit_log, progress=False, recorded_profile=belief)
    cal = log_setup(load_raw_log(cal_log))
    estimate = estimate_zero_angle(cal.data, "motion", config=cal.config, fc_prior=cal.fc_prior)
    true_zero = truth.zero_angle.value_rad
    orbit = load_raw_log(orbit_log)
    sim = HangarSimulator(SCENARIOS["orbit"], seed)
    tags = {}
    for stream, setup in (
        ("believed", log_setup(orbit)),
        ("calibrated", log_setup(orbit, zero_angle_rad=estimate.zero_angle_rad)),
        ("true values", log_setup(orbit, profile=truth)),
    ):
        result = process_log(setup.data, setup.config)
        tags[stream] = tag_errors(result.trajectory.stamps_ns, result.trajectory.T, sim)
    return Result(
        case.name,
        seed,
        math.degrees(belief.zero_angle.value_rad - true_zero),
        math.degrees(estimate.zero_angle_rad - true_zero),
        math.degrees(estimate.sigma_rad),
        tags,
    )


def table(results: list[Result]) -> list[str]:
    lines = [
        "| case | seed | zero error before ° | after calibration ° | σ ° | tags believed RMSE / "
        "max cm | tags calibrated RMSE / max cm | tags true values RMSE / max cm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        cells = [f"{100 * r.tags[s][0]:.1f} / {100 * r.tags[s][1]:.1f}" for s in
                 ("believed", "calibrated", "true values")]  # fmt: skip
        lines.append(
            f"| {r.case} | {r.seed} | {r.zero_error_before_deg:+.2f} | "
            f"{r.zero_error_after_deg:+.3f} | {r.sigma_deg:.3f} | " + " | ".join(cells) + " |"
        )
    return lines


def summary(results: list[Result]) -> list[str]:
    lines = [
        "| case | zero error after, median abs ° | worst ° | median σ ° | tags calibrated median "
        "RMSE cm | worst tag cm | tags true values median RMSE cm |",
        "|---|---|---|---|---|---|---|",
    ]
    for case in CASES:
        rs = [r for r in results if r.case == case.name]
        if not rs:
            continue
        after = np.abs([r.zero_error_after_deg for r in rs])
        lines.append(
            f"| {case.name} | {np.median(after):.3f} | {after.max():.3f} | "
            f"{np.median([r.sigma_deg for r in rs]):.3f} | "
            f"{100 * np.median([r.tags['calibrated'][0] for r in rs]):.1f} | "
            f"{100 * max(r.tags['calibrated'][1] for r in rs):.1f} | "
            f"{100 * np.median([r.tags['true values'][0] for r in rs]):.1f} |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[200, 201, 202])
    parser.add_argument("--cases", nargs="+", choices=[c.name for c in CASES])
    parser.add_argument("--out", type=Path, default=Path("bench/results/chain.md"))
    args = parser.parse_args(argv)
    cases = [c for c in CASES if not args.cases or c.name in args.cases]
    started = time.perf_counter()
    results: list[Result] = []
    with tempfile.TemporaryDirectory(prefix="tam-chain-") as tmp:
        for seed in args.seeds:
            for case in cases:
                t0 = time.perf_counter()
                results.append(run(case, seed, Path(tmp)))
                r = results[-1]
                print(f"seed {seed} {case.name}: zero {r.zero_error_after_deg:+.3f}° ± "
                      f"{r.sigma_deg:.3f}°, tags calibrated {100 * r.tags['calibrated'][0]:.1f} cm "
                      f"RMSE ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)  # fmt: skip
    command = "python bench/chain.py " + " ".join(argv if argv is not None else sys.argv[1:])
    report = [
        f"# The chain: mis-set drone → calibration manoeuvre → tam calibrate → tam process → "
        f"photo tags (seeds {', '.join(map(str, args.seeds))})",
        "",
        f"{time.strftime('%Y-%m-%d')}, `{platform.platform()}`, {os.cpu_count()} cores; "
        f"`{command.strip()}`; {time.perf_counter() - started:.0f} s.",
        "",
        f"Calibration: the `calibration` scenario, {CALIBRATION_S:g} s, motion method. Orbit: "
        f"{ORBIT_S:g} s, tags every {EXPOSURE_EVERY_S:g} s after {WARM_UP_S:g} s, the camera "
        "position against the simulator's truth (no alignment). 'believed': the orbit processed "
        "with what the drone recorded; 'calibrated': with the zero angle tam calibrate found; "
        "'true values': with the simulator's own profile.",
        "",
        *summary(results),
        "",
        *table(results),
        "",
    ]
    text = "\n".join(report)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
