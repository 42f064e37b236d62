"""Benchmark: replay of a 30-minute flight log (DESIGN §6: seek anywhere ≤ 300 ms, 0.1×–10×).

The log is made once (cached, ``--cache``) in the flight format the server records: the
simulator's true trajectory as ``/tam/pose`` at 50 Hz (the corrected pose; the odometry itself is
not run for 30 min), its flight controller's RO as ``/fc/odometry`` at 10 Hz, ``/tam/status`` at
1 Hz (the agent's ``build_status``), and ``/tam/sweep`` at 1 Hz: simulated sweeps at the true pose,
downsampled as the agent streams them (``agent.live.cloud``). Sweeps are simulated over one loop
of the scenario and repeated on later loops (the drone is at the same pose; a full sweep costs
~0.2 s to ray-cast), so the map stops growing after the first loop, as it does live.

Measured: list (the flight library's ``list_flights`` if present, else a directory scan), open
(index + poses + map timeline), 20 seeks to random times (p50/p95), playback at 10× (lag of each
message behind its due wall time), file size per minute.

Run: ``python bench/replay.py [--minutes 30] [--cache /tmp/tam-replay-bench] [--seeks 20]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agent.live.cloud import downsample_sweep
from agent.live.monitor import SensorMonitor
from agent.live.status import AgentCounters, SystemLoad, build_status
from agent.odometry.tracker import SweepHealth
from agent.rawlog.writer import RawLogWriter
from agent.sim.flight_controller import FlightControllerModel
from agent.sim.runner import scenario_by_name
from agent.sim.simulator import HangarSimulator
from shared import msgs
from shared.conversions import odometry_msg
from shared.pointcloud import xyz_pointcloud2
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_FC_ODOMETRY, TOPIC_TAM_POSE, TOPIC_TAM_STATUS, TOPIC_TAM_SWEEP

POSE_RATE_HZ = 50
FC_DECIMATION = 10
"""The simulated FC runs at 100 Hz; every 10th sample is written (10 Hz)."""
SWEEP_PERIOD_S = 1.0
LINK_LATENCY_NS = 30_000_000
"""Log time (server receive) = stamp + this."""
SEEK_TARGET_P95_MS = 300.0
PLAYBACK_SPEED = 10.0
PLAYBACK_FLIGHT_S = 60.0
TICK_S = 0.05
DRONE_ID = "bench"
SCENARIO = "orbit"
SEED = 1
CHUNK_S = 60.0


def _write_raw(writer: RawLogWriter, topic: str, msg: msgs.Message, stamp_ns: int) -> None:
    writer.write_raw(topic, msgs.type_name(msg), msgs.encode(msg), stamp_ns + LINK_LATENCY_NS)


def generate_flight(path: Path, duration_s: float) -> None:
    """Write the simulated flight log (see the module docstring), with a progress bar."""
    sim = HangarSimulator(scenario_by_name(SCENARIO), SEED)
    fc = FlightControllerModel(sim.trajectory, np.random.default_rng([SEED, 2]))
    loop_s = sim.trajectory.period_s
    sweeps: dict[int, np.ndarray] = {}
    health = SweepHealth(120, 0.01, 0, False, 40.0)
    tmp = path.with_suffix(".part")
    metadata = {"flight": {"drone": DRONE_ID, "server_version": "bench", "started_ns": ""}}
    with RawLogWriter(tmp, metadata=metadata) as writer, tqdm(
        total=int(duration_s), unit="s", desc="simulated flight", file=sys.stderr
    ) as bar:
        writer.add_calibration(sim.true_zero_angle_rad, "sim")
        t0 = 0.0
        while t0 < duration_s:
            t1 = min(t0 + CHUNK_S, duration_s)
            chunk = fc.next_chunk(t1)
            fc_ns = sim.to_ns(chunk.times_s)
            pose_t = np.arange(np.ceil(t0 * POSE_RATE_HZ), np.ceil(t1 * POSE_RATE_HZ)) / POSE_RATE_HZ
            true_T = sim.trajectory.state(pose_t).T_odom_base
            events: list[tuple[int, int, str, msgs.Message]] = []
            for i, stamp in enumerate(sim.to_ns(pose_t).tolist()):
                events.append((stamp, 0, TOPIC_TAM_POSE, odometry_msg(stamp, true_T[i])))
            for i in range(0, len(fc_ns), FC_DECIMATION):
                stamp = int(fc_ns[i])
                events.append((stamp, 1, TOPIC_FC_ODOMETRY,
                               odometry_msg(stamp, chunk.T_odom_base_ro[i])))  # fmt: skip
            for second in range(int(np.ceil(t0)), int(np.ceil(t1))):
                stamp = int(sim.to_ns(np.array([float(second)]))[0])
                status = build_status(stamp, DRONE_ID, SensorMonitor(), {}, health,
                                      AgentCounters(0, 0, 0, True, 0, 0, 3),
                                      SystemLoad(30.0, 400.0))  # fmt: skip
                events.append((stamp, 2, TOPIC_TAM_STATUS, status))
                slot = int(np.floor((second % loop_s) / SWEEP_PERIOD_S))
                if slot not in sweeps:
                    sweeps[slot] = downsample_sweep(sim.sweep_points_odom(slot * SWEEP_PERIOD_S))
                events.append((stamp, 3, TOPIC_TAM_SWEEP, xyz_pointcloud2(stamp, sweeps[slot])))
                bar.update(1)
            events.sort(key=lambda e: (e[0], e[1]))
            for stamp, _, topic, msg in events:
                _write_raw(writer, topic, msg, stamp)
            t0 = t1
    tmp.replace(path)
