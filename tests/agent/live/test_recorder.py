"""The onboard recorder's log times: header stamps, and now for what has none."""

from __future__ import annotations

import time
from pathlib import Path

from agent.live.recorder import OnboardRecorder
from agent.rawlog import RawLogReader
from shared import conversions as conv
from shared import msgs
from shared.topics import TOPIC_CAMERA, TOPIC_JOINT_STATES

STAMP_NS = 1_765_000_000_123_000_000


def test_unstamped_messages_are_logged_at_receipt_not_at_1970(tmp_path: Path) -> None:
    recorder = OnboardRecorder(tmp_path, "d1", zero_angle_rad=0.0, calibration_source="test")
    recorder.start()
    before_ns = time.time_ns()
    recorder.write(TOPIC_JOINT_STATES, conv.joint_state_msg(STAMP_NS, 0.5, 3.1))
    photo = msgs.CompressedImage(header=conv.header(0, "camera_optical#4"), format="jpeg")
    recorder.write(TOPIC_CAMERA, photo)  # exposure time unknown: stamp 0
    recorder.close()
    after_ns = time.time_ns()
    logged = {topic: t for topic, t, _ in RawLogReader(recorder.path).messages()}
    assert logged[TOPIC_JOINT_STATES] == STAMP_NS
    assert before_ns <= logged[TOPIC_CAMERA] <= after_ns
