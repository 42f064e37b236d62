"""The rate prior (beyond the thesis): a sweep's correction is expected to grow at the rate the
previous sweep's did, and the data's solution is fused with that expectation unless the two
disagree.

RO's errors are slow biases (the FC's velocity and yaw-rate bias), so the correction ξ one sweep
needs is close to what the sweep before it needed. Where the scene fixes a direction weakly (a
hangar's length 30 m from either end wall) the data's ξ wanders by its σ each sweep and the map
slides with it; fused with the carried rate it follows the bias instead. Where the scene fixes a
direction not at all, the rate is carried on rather than RO's motion. The gate keeps the snap:
a sweep that re-finds the map after a drift disagrees with the carried rate by many σ, and then
the data's solution stands alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.odometry.config import MatchingConfig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class RatePrior:
    """What the previous sweep predicts for this one's ξ (rotation, translation about this
    sweep's pivot), its information, and the gate in σ."""

    mean: FloatArray
    information: FloatArray
    gate_sigma: float

    @classmethod
    def carried(
        cls,
        previous_xi: FloatArray,
        span_ratio: float,
        transport: FloatArray,
        config: MatchingConfig,
    ) -> RatePrior:
        """The previous sweep's ``previous_xi`` at the same rate over this sweep (``span_ratio``:
        this sweep's span over the previous one's), moved to this sweep's pivot (``transport``,
        6×6), within ``config.rate_prior_sigma_*``."""
        sigmas = [config.rate_prior_sigma_rad] * 3 + [config.rate_prior_sigma_m] * 3
        return cls(
            span_ratio * transport @ previous_xi,
            np.diag(1.0 / np.square(sigmas)),
            config.rate_prior_gate_sigma,
        )

    def fusion_step(self, xi: FloatArray, information: FloatArray) -> FloatArray | None:
        """The move from the data's solution ``xi`` (with its ``information``) to its fusion with
        this prior, or None when the two disagree beyond the gate: the innovation's squared
        Mahalanobis distance, both uncertainties counted, above ``gate_sigma²``."""
        innovation = self.mean - xi
        S = np.linalg.inv(information) + np.linalg.inv(self.information)
        if float(innovation @ np.linalg.solve(S, innovation)) > self.gate_sigma**2:
            return None
        step = np.linalg.solve(information + self.information, self.information @ innovation)
        return np.asarray(step, dtype=np.float64)
