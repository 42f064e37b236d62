"""What is believed about the flight controller's velocity bias before a calibration looks at data.

The motion method compares LiDAR odometry's displacements with the flight controller's, whose
body-frame velocity carries a slowly wandering bias b(t) (the thing that makes dead reckoning
drift). The estimator models b as an Ornstein–Uhlenbeck process per horizontal axis (stationary
σ, correlation time τ) and *measures* σ and τ from the flight itself (type-II maximum likelihood,
averaged over a grid); :class:`FcBiasPrior` only centres that grid's prior, so a drone whose FC is
four times worse than its profile says still gets an honest σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agent.calibration.errors import CalibrationError

DEFAULT_FC_BIAS_SIGMA_M_S = 0.05
"""Typical 1σ of a PX4 EKF2 / ArduPilot EKF3 body-velocity estimate indoors without GNSS:
optical flow or visual-inertial odometry over a hangar floor errs by 1–5 cm/s (flow scale and
texture, VIO drift), the top of that range taken so an unknown FC is not assumed good."""
DEFAULT_FC_BIAS_TIME_S = 60.0
"""Typical correlation time of that error: it wanders over tens of seconds to minutes as the
floor's texture, the lighting and the height change under the drone."""
SIGMA_SPREAD_FACTOR = 4.0
"""1σ width of the prior on the bias level, as a factor either way (log-normal): from a
well-textured VIO (≈ 1 cm/s) to optical flow over a bare, glossy floor (≈ 20 cm/s) is within
2σ of the default. Broad, so the data decide the level."""
TIME_SPREAD_FACTOR = 3.0
"""1σ width of the prior on the correlation time, as a factor either way (log-normal)."""


@dataclass(frozen=True, slots=True)
class FcBiasPrior:
    """The centre of the prior on the FC's body-velocity bias: its stationary 1σ per horizontal
    axis (m/s) and its correlation time (s). A drone profile's FC figures go here; the default
    is a broad guess from typical PX4/ArduPilot velocity-estimate errors (see the constants)."""

    sigma_m_s: float = DEFAULT_FC_BIAS_SIGMA_M_S
    time_s: float = DEFAULT_FC_BIAS_TIME_S

    def __post_init__(self) -> None:
        for name, value in (("sigma_m_s", self.sigma_m_s), ("time_s", self.time_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise CalibrationError(f"FC bias prior {name} must be positive, got {value}")
