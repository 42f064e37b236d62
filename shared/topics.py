"""Topic names of the raw log and the stream (DESIGN §4)."""

from __future__ import annotations

TOPIC_SCAN = "/scan"
TOPIC_JOINT_STATES = "/motor/joint_states"
TOPIC_FC_ODOMETRY = "/fc/odometry"
TOPIC_IMU = "/imu/data"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_GROUND_TRUTH = "/ground_truth/pose"
TOPIC_CAMERA = "/camera/image/compressed"
TOPIC_TAM_POSE = "/tam/pose"
TOPIC_TAM_SWEEP = "/tam/sweep"
TOPIC_TAM_STATUS = "/tam/status"
