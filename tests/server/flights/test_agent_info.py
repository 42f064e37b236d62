"""``cmd/info`` replies → flight metadata records (calibration, agent, camera)."""

from __future__ import annotations

import numpy as np

from server.flights.agent_info import info_records
from shared import camera


def test_info_with_a_camera_model_records_it() -> None:
    model = camera.camera_metadata(camera.PinholeIntrinsics.from_hfov(), camera.camera_mount())
    records = info_records(
        {
            "drone_id": "d1",
            "zero_angle_rad": 0.0375,
            "calibration_source": "file",
            "config_yaml": "a: 1\n",
            "version": "0.1.0",
            "camera": model,
        }
    )
    assert records["calibration"]["zero_angle_rad"] == "0.0375"
    assert records["agent"] == {"drone_id": "d1", "version": "0.1.0", "config_yaml": "a: 1\n"}
    intrinsics, T = camera.parse_camera_metadata(records["camera"])
    assert (
        np.allclose(T, camera.camera_mount()) and intrinsics == camera.PinholeIntrinsics.from_hfov()
    )


def test_no_or_malformed_camera_is_left_out() -> None:
    assert "camera" not in info_records({"drone_id": "d1", "camera": None})
    assert "camera" not in info_records({"drone_id": "d1", "camera": {"intrinsics": "{"}})
    assert "calibration" not in info_records({"zero_angle_rad": float("nan")})


def test_the_drones_profile_is_recorded_when_its_hash_matches() -> None:
    from agent.profile import DroneProfile, profile_record

    record = profile_record(DroneProfile(drone_id="d1"))
    info = {"drone_id": "d1", "profile_yaml": record["yaml"], "profile_hash": record["hash"]}
    assert info_records(info)["profile"] == record
    altered = {**info, "profile_yaml": record["yaml"].replace("d1", "d2")}
    assert "profile" not in info_records(altered)
    assert "profile" not in info_records({"drone_id": "d1", "profile_yaml": 3})
