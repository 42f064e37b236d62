"""Configuration of registration, odometry and mapping: one pydantic model, documented defaults.

``tam process --config cfg.yaml`` loads overrides from YAML; ``tam process --dump-config``
prints the defaults; the effective configuration is saved beside every result.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agent.lidar.encoder import ENCODER_SMOOTHING_S
from shared.errors import TamError


class ConfigError(TamError):
    """A configuration file that cannot be read or does not validate."""


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RegistrationConfig(_Section):
    """Scan → points → features (thesis ch. 7)."""

    encoder_smoothing_s: float = Field(
        ENCODER_SMOOTHING_S,
        ge=0.0,
        description="θ from a parabola fitted to the servo readings this far either side of a "
        "beam (averages the encoder's 0.088° ticks out; 0: interpolate between readings)",
    )
    min_range_m: float = Field(0.5, description="ranges below are the airframe: dropped")
    max_range_m: float = Field(30.0, description="ranges above are treated as no return")
    window: int = Field(7, description="smoothness window of eq. 7-1 (odd, beams)")
    sub_scans: int = Field(4, description="sub-scans per scan, features picked in each")
    extreme_corners: int = Field(2, description="extreme corners per sub-scan")
    corners: int = Field(20, description="corners (incl. extreme) per sub-scan")
    extreme_surfaces: int = Field(4, description="extreme surfaces per sub-scan")
    corner_smoothness: float = Field(0.005, description="c above: corner candidate")
    corner_noise_floor_m: float = Field(
        0.05, description="corner candidates also need c·|X| (mean offset, m) above ~4σ of noise"
    )
    surface_smoothness: float = Field(0.005, description="c below: surface candidate")
    neighbour_suppression: int = Field(5, description="beams either side a pick suppresses")
    occlusion_jump_m: float = Field(0.3, description="depth jump that marks an occluded edge")
    occlusion_margin_beams: int = Field(5, description="beams dropped on the far side of a jump")
    grazing_gap_factor: float = Field(
        8.0, description="neighbour gap above factor·r·Δα on both sides: beam grazes the surface"
    )
    min_last_sweep_fraction: float = Field(
        0.25,
        ge=0.0,
        le=1.0,
        description="end of a log: the partial sweep in progress is processed if it covers this "
        "fraction of a half turn (else the log's last second is extrapolated from the one before)",
    )


class MatchingConfig(_Section):
    """Correspondence search and the robust (Cauchy) least-squares solve (thesis §8-2, §8-3)."""

    extreme_only: bool = Field(
        False,
        description="sweep-to-sweep matching with extreme features only (the thesis); all "
        "corners and downsampled surfaces are ~3x more accurate on the simulator",
    )
    source_surface_voxel_m: float = Field(1.0, description="downsampling of sweep surfaces")
    neighbours: int = Field(5, description="target points per line/plane fit")
    max_neighbour_distance_m: float = Field(1.0, description="farthest target point used in a fit")
    max_residual_m: float = Field(0.2, description="correspondences farther are dropped")
    robust_scale_m: float = Field(
        0.02, description="Cauchy loss scale: residuals beyond count less"
    )
    correspondence_rounds: int = Field(3, description="correspondence searches per sweep")
    solver_iterations: int = Field(2, description="Gauss-Newton steps per correspondence round")
    point_sigma_m: float = Field(0.02, description="σ of a point-to-line/plane residual")
    prior_sigma_rad: float = Field(0.02, description="RO prior: rotation increment σ per sweep")
    prior_sigma_m: float = Field(0.1, description="RO prior: translation increment σ per sweep")
    rate_prior_sigma_m: float = Field(
        0.005,
        ge=0.0,
        description="rate prior (beyond the thesis): each sweep's correction is expected to grow "
        "at the previous sweep's rate, within this σ (m per sweep); RO's velocity errors are "
        "slow biases, so where the scene fixes a direction weakly the estimate follows that "
        "rate instead of sliding, and where it fixes none it carries the rate on instead of "
        "RO's drift (0: off, RO's motion there, as the thesis)",
    )
    rate_prior_sigma_rad: float = Field(
        1e-3, gt=0.0, description="...and of its rotation (rad per sweep)"
    )
    rate_prior_gate_sigma: float = Field(
        4.0,
        gt=0.0,
        description="the data and the rate prior disagreeing beyond this many σ (Mahalanobis, "
        "both uncertainties): the data win alone (a snap back onto the map after a drift)",
    )
    redeskew_first_sweep: bool = Field(
        True,
        description="re-deskew the first sweep at the correction's rate measured after it (else "
        "it keeps RO's drift over its second, and so does the map built on it)",
    )
    redeskew_rate_sweeps: int = Field(
        3,
        ge=1,
        description="sweeps after the second whose mean correction rate re-deskews the first "
        "(the sweeps up to then are redone against it; 1: the third sweep's rate)",
    )
    gyro_heading_weight: float = Field(
        0.75,
        ge=0.0,
        le=1.0,
        description="with /imu/data, the gyro's share of RO's heading within seconds (0: RO's "
        "alone): RO's yaw walks and bends each sweep by ~0.015°, which a correction linear "
        "between knots cannot follow; 0.75 weighs the two walks by the other's variance "
        "(the simulated FC 0.02°/√s, its gyro 0.0115°/√s)",
    )
    gyro_heading_highpass_s: float = Field(
        10.0,
        gt=0.0,
        description="time constant (s) of the high-pass that keeps only the fast part of the "
        "gyro's heading: its bias and slow drift stay out",
    )
    min_first_sweep_fraction: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="the sweep that seeds the map must cover this fraction of a half turn (a log "
        "or a flight often starts mid-sweep: a few scans fix the frame's yaw badly)",
    )
    degeneracy_sigma_m: float = Field(
        0.02,
        description="directions the data fix worse than this σ (m, or rad at 1 m) keep RO",
    )


class MappingConfig(_Section):
    """Keyframe local map (beyond the thesis, ch. 12)."""

    enabled: bool = True
    keyframe_spacing_m: float = Field(4.0, description="new keyframe after moving this far")
    keyframe_angle_deg: float = Field(15.0, description="...or turning this much")
    match_keyframes: int = Field(2, description="nearest keyframes a sweep is refined against")
    loop_smoothing: bool = Field(
        True,
        description="tam process: re-solve all sweep poses at once from every match (a pose "
        "graph), so a drift the map kept until the loop closed goes back into the sweeps that "
        "let it in",
    )
    live_smoothing_sweeps: int = Field(
        2,
        ge=0,
        description="live: re-solve the pose graph every this many sweeps and republish the "
        "poses it moved as /tam/path, so photos are retagged in flight (0: off; the forward "
        "pass and /tam/pose are unchanged)",
    )
    live_smoothing_window: int = Field(
        180,
        ge=3,
        description="live: the newest sweeps each re-solve moves; older ones stay where the "
        "last re-solve left them (a fixed-lag smoother: 180 sweeps, 3 min)",
    )
    smoothing_rate_sigma_m: float = Field(
        0.01,
        gt=0.0,
        description="hindsight motion prior: σ of a change of the correction's translation rate "
        "from one sweep to the next (RO's velocity errors are slow biases)",
    )
    smoothing_rate_sigma_rad: float = Field(
        1e-3, gt=0.0, description="...and of its rotation rate, per sweep"
    )
    max_keyframes: int = Field(150, description="bound on the map (farthest dropped first)")
    unfrozen_keyframes: int = Field(
        20,
        ge=0,
        description="newest keyframes kept with their grid; older ones have all planes fitted and "
        "the grid dropped (0.7 instead of 3 MB each, same matches)",
    )


class MotionConfig(_Section):
    """No-motion detection (thesis 12-2 item 5)."""

    still_translation_m: float = Field(0.01, description="sweep motion below: standing still")
    still_rotation_rad: float = Field(0.002, description="sweep rotation below: standing still")


class LevelingConfig(_Section):
    """The floor seen by the first sweep (agent/odometry/leveling.py)."""

    enabled: bool = Field(True, description="level the start on the floor (assumes a level floor)")
    min_height_m: float = Field(0.3, description="floor points lie this far below the drone")
    max_radius_m: float = Field(15.0, description="floor points within this horizontal distance")
    min_points: int = Field(300, description="fewer floor points: FC attitude kept")
    max_tilt_deg: float = Field(3.0, description="floor normal farther from FC's up: not a floor")
    max_rms_m: float = Field(0.03, description="rougher floor fit: FC attitude kept")
    floor_constraint: bool = Field(True, description="match later sweeps to that floor too")
    floor_band_m: float = Field(0.15, description="points this close to the floor plane match it")
    floor_search_sweeps: int = Field(
        60, description="no floor under the first sweep (on the ground): look this many more"
    )
    level_redeskewed: bool = Field(
        True,
        description="level on the floor of the re-deskewed first sweep, the one every later sweep "
        "matches (else on the sweep as RO deskewed it: the two differ by ~0.02°)",
    )
    height_scans: int = Field(
        8,
        ge=0,
        description="the floor's height (so the frame's z) from the sweep's first this many scans "
        "(0.2 s), before the FC's barometer has walked; 0: from the whole sweep",
    )
    hindsight: bool = Field(
        True,
        description="tam process: after the pose graph, re-level the frame on the floor that "
        "every sweep saw (the first sweep's floor alone leaves ~0.02° of tilt)",
    )


class TamConfig(_Section):
    """Everything registration, odometry and mapping read."""

    registration: RegistrationConfig = RegistrationConfig()
    matching: MatchingConfig = MatchingConfig()
    mapping: MappingConfig = MappingConfig()
    motion: MotionConfig = MotionConfig()
    leveling: LevelingConfig = LevelingConfig()

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(), sort_keys=False)

    @classmethod
    def from_yaml(cls, path: Path) -> TamConfig:
        return cls.model_validate(read_overrides(path))


def read_overrides(path: Path) -> dict[str, Any]:
    """The settings a YAML file gives (any subset of :class:`TamConfig`), validated."""
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read config {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config {path}: expected a mapping of sections")
    try:
        TamConfig.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"config {path}: {where}: {first['msg']}") from exc
    return data
