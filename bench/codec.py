"""Benchmark: encode/decode of a 1081-beam LaserScan, shared.msgs vs mcap_ros2's generic codec;
and the ``/tam/path`` field reader (shared.cdr_fields) vs decoding the whole message.

Run: ``python bench/codec.py [--runs N]``. Prints medians in ms and the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from shared import conversions as conv
from shared import msgs, se3
from shared.cdr_fields import path_frame_stamps_poses

HOKUYO_BEAMS = 1081
HOKUYO_STEP_RAD = np.deg2rad(0.25)
SCAN_PERIOD_S = 0.025
SCAN_TYPE = "sensor_msgs/msg/LaserScan"
PATH_POSES = 50


def _scan() -> msgs.LaserScan:
    rng = np.random.default_rng(0)
    half_fov_rad = HOKUYO_STEP_RAD * (HOKUYO_BEAMS - 1) / 2
    return msgs.LaserScan(
        header=msgs.Header(stamp=msgs.Time.from_ns(1_700_000_000_000_000_000), frame_id="laser"),
        angle_min=-half_fov_rad,
        angle_max=half_fov_rad,
        angle_increment=HOKUYO_STEP_RAD,
        time_increment=SCAN_PERIOD_S / 1440,
        scan_time=SCAN_PERIOD_S,
        range_min=0.1,
        range_max=30.0,
        ranges=rng.uniform(0.1, 30.0, HOKUYO_BEAMS).astype(np.float32),
        intensities=rng.uniform(0, 4000, HOKUYO_BEAMS).astype(np.float32),
    )


def _median_ms(fn: Callable[[], Any], runs: int) -> float:
    for _ in range(max(runs // 10, 3)):
        fn()  # warm up
    samples = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples) * 1e3


def main(runs: int) -> None:
    scan = _scan()
    schema = msgs.schema_text(SCAN_TYPE)
    ref_encode = serialize_dynamic(SCAN_TYPE, schema)[SCAN_TYPE]
    ref_decode = generate_dynamic(SCAN_TYPE, schema)[SCAN_TYPE]
    plain = {
        "header": {"stamp": {"sec": scan.header.stamp.sec, "nanosec": 0}, "frame_id": "laser"},
        "angle_min": scan.angle_min,
        "angle_max": scan.angle_max,
        "angle_increment": scan.angle_increment,
        "time_increment": scan.time_increment,
        "scan_time": scan.scan_time,
        "range_min": scan.range_min,
        "range_max": scan.range_max,
        "ranges": scan.ranges.tolist(),
        "intensities": scan.intensities.tolist(),
    }
    data = msgs.encode(scan)
    rows = [
        (
            "encode",
            _median_ms(lambda: msgs.encode(scan), runs),
            _median_ms(lambda: ref_encode(plain), runs),
        ),
        (
            "decode",
            _median_ms(lambda: msgs.decode(SCAN_TYPE, data), runs),
            _median_ms(lambda: ref_decode(data), runs),
        ),
    ]
    print(f"LaserScan({HOKUYO_BEAMS}) CDR, {len(data)} bytes, median of {runs} runs")
    print(f"{'op':<8}{'shared.msgs ms':>16}{'mcap_ros2 ms':>16}{'ratio':>10}")
    for op, ours_ms, ref_ms in rows:
        print(f"{op:<8}{ours_ms:>16.4f}{ref_ms:>16.4f}{ref_ms / ours_ms:>9.1f}x")
    path = _path()
    path_data = msgs.encode(path)
    fast_ms = _median_ms(lambda: path_frame_stamps_poses(path_data), runs)
    full_ms = _median_ms(lambda: msgs.decode(msgs.Path, path_data), runs)
    print(
        f"/tam/path ({len(path.poses)} poses, {len(path_data)} bytes): field reader "
        f"{fast_ms:.4f} ms, full decode {full_ms:.4f} ms, {full_ms / fast_ms:.1f}x"
    )


def _path() -> msgs.Path:
    """A refined path as the agent sends it: one sweep's knot interval at 50 Hz."""
    stamps = 1_765_000_000_000_000_000 + 20_000_000 * np.arange(PATH_POSES)
    poses = [
        conv.pose_stamped_msg(int(t), se3.from_rotvec_translation([0, 0, 0.01 * i], [i, 0, 5]))
        for i, t in enumerate(stamps)
    ]
    return msgs.Path(header=conv.header(int(stamps[-1]), conv.FRAME_ODOM), poses=poses)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=2000)
    main(parser.parse_args().runs)
