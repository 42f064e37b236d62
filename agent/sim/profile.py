"""The simulated drone's own profile: the simulator's truths (mount, zero angle, camera, noise),
written into every simulated log so that ``tam process`` and ``tam calibrate`` treat a simulated
log exactly like a real drone's, and ``tam demo`` / ``tam sim`` need no profile file."""

from __future__ import annotations

import math

from agent.profile.model import (
    Camera,
    DroneProfile,
    FcCharacteristics,
    GyroCharacteristics,
    Intrinsics,
    LaserCharacteristics,
    Sensors,
    Transform,
    ZeroAngle,
)
from agent.sim.flight_controller import FC_PERIOD_S, FcNoise
from agent.sim.lidar import LidarNoise
from agent.sim.simulator import HangarSimulator
from shared import camera

SIM_DRONE_ID = "d1"


def simulator_sensors(lidar: LidarNoise, fc: FcNoise) -> Sensors:
    """The profile's sensor figures of a simulated drone: its noise models' own parameters."""
    gyro_arw_rad = fc.gyro_white_rad_s * math.sqrt(FC_PERIOD_S)  # white per sample → per √s
    return Sensors(
        laser=LaserCharacteristics(range_noise_m=lidar.matte_sigma_m),
        fc=FcCharacteristics(
            velocity_bias_sigma_m_s=fc.velocity_bias_m_s,
            velocity_bias_time_s=fc.velocity_bias_time_constant_s,
            heading_walk_deg_per_sqrt_s=math.degrees(fc.yaw_walk_rad_per_sqrt_s),
        ),
        gyro=GyroCharacteristics(noise_density_deg_s_sqrt_hz=math.degrees(gyro_arw_rad)),
    )


def simulator_profile(
    simulator: HangarSimulator,
    drone_id: str = SIM_DRONE_ID,
    *,
    zero_angle_rad: float | None = None,
) -> DroneProfile:
    """The profile of ``simulator``'s drone; ``zero_angle_rad`` replaces the true zero angle
    (a mis-calibrated drone's belief, as ``tam sim --zero-angle-recorded`` records)."""
    true_zero = simulator.true_zero_angle_rad
    believed = true_zero if zero_angle_rad is None else zero_angle_rad
    intrinsics = camera.PinholeIntrinsics.from_hfov()
    return DroneProfile(
        drone_id=drone_id,
        laser_mount=Transform.from_matrix(simulator.T_base_laser_mount),
        camera=Camera(
            mount=Transform.from_matrix(camera.camera_mount()),
            intrinsics=Intrinsics(**intrinsics.to_dict()),
        ),
        zero_angle=ZeroAngle(
            value_rad=believed,
            sigma_rad=0.0 if believed == true_zero else None,
            source="simulator",
            by="simulator",
        ),
        sensors=simulator_sensors(simulator.lidar_noise, simulator.fc_noise),
    )
