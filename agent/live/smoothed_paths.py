"""Live hindsight's ``/tam/path`` updates: the knot intervals a re-solve moved, republished.

Each sweep's interval is published once as the forward pass settled it (:class:`RefinedPath`,
``correction.corrections_at(t) @ RO(t)`` with RO's heading blended). Every few sweeps
``LidarOdometry.smooth_recent`` re-solves the newest knots from every match so far (a fixed-lag
smoother): a slide the map let in is pulled back once later sweeps see past it, as ``tam
process`` does in hindsight. :class:`SmoothedPaths` keeps the RO poses each interval was
published with and the knot moves last published, and turns a re-solve into the paths to send
again: the intervals whose poses moved by more than :data:`REPUBLISH_MIN_M` /
:data:`REPUBLISH_MIN_RAD`, contiguous ones joined into one path. The ground station lets a later
path win over an earlier one where they overlap, and retags the photos it covers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agent.odometry.motion_model import SweepCorrection
from agent.odometry.tracker import RecentSmoothing

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

REPUBLISH_MIN_M = 5e-4
"""A knot whose move changed less than this (m) since it was last published is not sent
again (a photo's tag would change by less; tags are held to 3 cm)."""
REPUBLISH_MIN_RAD = 1e-4
"""...and its turn less than this (rad, 0.006°; tags are held to 0.3°)."""
PathPoses = tuple[IntArray, FloatArray]
"""``(stamps_ns (N,) strictly increasing, T_odom_base (N, 4, 4))``."""


@dataclass
class SmoothedPaths:
    """The published intervals of the newest knots, and what a re-solve changes of them."""

    _ro: dict[int, tuple[IntArray, FloatArray]] = field(default_factory=dict)
    """Per interval end (ns): the path's stamps and the RO poses (heading blended) there."""
    _published: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))
    """Each knot's move (ω, v) as last published (the forward pass: zero)."""

    def remember(self, correction: SweepCorrection, stamps_ns: IntArray, T_ro: FloatArray) -> None:
        """An interval as published by the forward pass (its knot not moved)."""
        self._ro[correction.t1_ns] = (stamps_ns, T_ro)

    def restart(self) -> None:
        """The odometry restarted its knots (the first sweep re-deskewed): all is forward again."""
        self._published = np.zeros((0, 6))

    def updates(self, smoothing: RecentSmoothing) -> list[PathPoses]:
        """The paths to publish for ``smoothing``: the re-solved intervals whose start or end knot
        moved beyond the thresholds since last published, oldest first, contiguous ones joined."""
        moves = smoothing.moves
        published = np.zeros_like(moves)
        kept = min(len(self._published), len(moves))
        published[:kept] = self._published[:kept]
        change = moves - published
        knot_moved = (np.linalg.norm(change[:, 3:], axis=1) > REPUBLISH_MIN_M) | (
            np.linalg.norm(change[:, :3], axis=1) > REPUBLISH_MIN_RAD
        )
        runs: list[list[tuple[int, SweepCorrection]]] = []
        for node, correction in enumerate(smoothing.corrections, start=smoothing.start):
            moved = knot_moved[node] or (node > 0 and knot_moved[node - 1])
            if not moved or correction.t1_ns not in self._ro:
                continue
            if runs and runs[-1][-1][0] == node - 1:
                runs[-1].append((node, correction))
            else:
                runs.append([(node, correction)])
        for run in runs:  # the knots published are now these
            first, last = run[0][0], run[-1][0]
            published[first : last + 1] = moves[first : last + 1]
        self._published = published
        self._forget_before(smoothing)
        return [self._joined([c for _, c in run]) for run in runs]

    def _joined(self, corrections: list[SweepCorrection]) -> PathPoses:
        stamps: list[IntArray] = []
        poses: list[FloatArray] = []
        for c in corrections:
            t, T_ro = self._ro[c.t1_ns]
            T = c.corrections_at(t) @ T_ro
            if stamps and t[0] <= stamps[-1][-1]:  # the shared knot: the later interval's
                stamps[-1], poses[-1] = stamps[-1][:-1], poses[-1][:-1]
            stamps.append(t)
            poses.append(T)
        return np.concatenate(stamps), np.concatenate(poses)

    def _forget_before(self, smoothing: RecentSmoothing) -> None:
        """Drop the intervals no later re-solve moves (before the window's first)."""
        if not smoothing.corrections:
            return
        oldest = smoothing.corrections[0].t1_ns
        for t1 in [t for t in self._ro if t < oldest]:
            del self._ro[t1]
