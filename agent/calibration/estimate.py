"""Pick an estimator by observability (``auto``) or run the one asked for."""

from __future__ import annotations

import logging

from agent.calibration.errors import CalibrationError, Unobservable
from agent.calibration.motion import Progress, estimate_motion
from agent.calibration.result import ZeroAngleEstimate
from agent.calibration.wall import estimate_wall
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
) -> ZeroAngleEstimate:
    """Estimate the zero angle from ``data`` (its ``zero_angle_rad`` is the starting guess).

    ``auto`` tries the wall method when the drone stood still in front of a wall, else the
    motion method; raises :class:`Unobservable` when neither can tell.
    """
    say = progress or (lambda _msg: None)
    if method == "wall":
        return estimate_wall(data)
    if method == "motion":
        return estimate_motion(data, config=config, progress=say)
    if method != "auto":
        raise CalibrationError(f"unknown method {method!r} (choose from {', '.join(CHOICES)})")
    try:
        estimate = estimate_wall(data)
        say("auto: the drone stood still facing a wall: wall method")
        return estimate
    except Unobservable as wall_error:
        say(f"auto: wall method not applicable ({wall_error}); trying the motion method")
        try:
            return estimate_motion(data, config=config, progress=say)
        except Unobservable as motion_error:
            raise Unobservable(f"neither method applies: {wall_error}; {motion_error}") from None
