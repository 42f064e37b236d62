"""The configuration an offline run (``tam process``, ``tam calibrate``, *Refine*) uses for a log.

The log's recorded drone profile decides, unless the caller gives one explicitly (which then
also replaces the log's mount and zero angle); ``--config`` overrides go on top; ``--zero-angle``
on top of everything. A log without a profile runs the defaults, and says so.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

from agent.calibration.fc_prior import FcBiasPrior
from agent.odometry.config import TamConfig
from agent.offline.log_data import RawLogData
from agent.profile import DroneProfile, T_base_laser_mount, odometry_config
from agent.profile.derive import merge

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class LogSetup:
    """What an offline run uses: the data (mount and θ possibly replaced), the configuration,
    the profile it came from (None: defaults) and a line saying so."""

    data: RawLogData
    config: TamConfig
    profile: DroneProfile | None
    description: str

    @property
    def fc_prior(self) -> FcBiasPrior | None:
        """The profile's FC velocity-bias figures, centring the motion calibration's prior
        (None: the calibration's own broad default)."""
        if self.profile is None:
            return None
        fc = self.profile.sensors.fc
        return FcBiasPrior(fc.velocity_bias_sigma_m_s, fc.velocity_bias_time_s)


def log_setup(
    data: RawLogData,
    *,
    profile: DroneProfile | None = None,
    overrides: dict[str, Any] | None = None,
    zero_angle_rad: float | None = None,
) -> LogSetup:
    """The setup for ``data``: ``profile`` (explicit) or the log's, ``overrides`` on top."""
    if profile is not None:
        data = dataclasses.replace(
            data,
            profile=profile,
            T_base_mount=T_base_laser_mount(profile),
            zero_angle_rad=profile.zero_angle.value_rad,
        )
        where = f"the given profile of {profile.drone_id}"
    elif data.profile is not None:
        profile = data.profile
        where = f"the log's profile of {profile.drone_id}"
    else:
        where = "no drone profile in the log: default configuration"
        logger.warning("%s: %s", data.path, where)
    if zero_angle_rad is not None:
        data = dataclasses.replace(data, zero_angle_rad=zero_angle_rad)
    if profile is not None:
        config = odometry_config(profile, overrides)
    else:
        config = TamConfig.model_validate(merge({}, overrides or {}))
    if overrides:
        where += ", with --config overrides"
    return LogSetup(data, config, profile, where)
