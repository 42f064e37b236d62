"""Pick an estimator by observability (``auto``) or run the one asked for."""

from __future__ import annotations

import logging

from agent.calibration.errors import CalibrationError, Unobservable
from agent.calibration.fc_prior import FcBiasPrior
from agent.calibration.motion import Progress, estimate_motion
from agent.calibration.result import ZeroAngleEstimate
from agent.calibration.wall import NOSE_SQUARE_SIGMA_RAD, estimate_wall
from agent.odometry.config import TamConfig
from agent.offline.log_data import RawLogData

logger = logging.getLogger(__name__)

CHOICES = ("wall", "motion", "auto")


def estimate_zero_angle(
    data: RawLogData,
    method: str = "auto",
    *,
    config: TamConfig | None = None,
    progress: Progress | None = None,
    fc_prior: FcBiasPrior | None = None,
    nose_square_sigma_rad: float = NOSE_SQUARE_SIGMA_RAD,
) -> ZeroAngleEstimate:
    """Estimate the zero angle from ``data`` (its ``zero_angle_rad`` is the starting guess).

    ``auto`` tries the wall method when the drone stood still in front of a wall, else the
    motion method; raises :class:`Unobservable` when neither can tell. ``fc_prior`` centres the
    motion method's prior on the FC's velocity bias (a drone profile's figures);
    ``nose_square_sigma_rad`` is how square the wall method assumes the nose was held.
    """
    say = progress or (lambda _msg: None)
    if method == "wall":
        return estimate_wall(data, nose_square_sigma_rad=nose_square_sigma_rad)
    if method == "motion":
        return estimate_motion(data, config=config, progress=say, fc_prior=fc_prior)
    if method != "auto":
        raise CalibrationError(f"unknown method {method!r} (choose from {', '.join(CHOICES)})")
    try:
        estimate = estimate_wall(data, nose_square_sigma_rad=nose_square_sigma_rad)
        say("auto: the drone stood still facing a wall: wall method")
        return estimate
    except Unobservable as wall_error:
        say(f"auto: wall method not applicable ({wall_error}); trying the motion method")
        try:
            return estimate_motion(data, config=config, progress=say, fc_prior=fc_prior)
        except Unobservable as motion_error:
            raise Unobservable(f"neither method applies: {wall_error}; {motion_error}") from None
