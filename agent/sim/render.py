"""Top-view picture of a point cloud in odom, coloured by height (Pillow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image

from agent.sim.hangar import HANGAR_HALF_LENGTH_M, HANGAR_HALF_WIDTH_M
from agent.sim.primitives import FloatArray
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator

DEFAULT_PIXEL_M = 0.05
MARGIN_M = 2.0
BACKGROUND_RGB = (16, 16, 24)
# Height colour ramp (blue → cyan → green → yellow → red), anchors at equal steps.
_RAMP_RGB = np.array(
    [[40, 60, 200], [30, 190, 230], [60, 210, 90], [240, 220, 40], [230, 60, 40]], dtype=float
)
HANGAR_BOUNDS_M = (
    -HANGAR_HALF_LENGTH_M - MARGIN_M,
    HANGAR_HALF_LENGTH_M + MARGIN_M,
    -HANGAR_HALF_WIDTH_M - MARGIN_M,
    HANGAR_HALF_WIDTH_M + MARGIN_M,
)
"""(x_min, x_max, y_min, y_max) of the default view, m."""


def height_colours(z_m: FloatArray, z_min_m: float, z_max_m: float) -> npt.NDArray[np.uint8]:
    """RGB (N, 3) for heights along the ramp, clipped to [z_min, z_max]."""
    span = max(z_max_m - z_min_m, 1e-9)
    s = np.clip((np.asarray(z_m) - z_min_m) / span, 0.0, 1.0) * (len(_RAMP_RGB) - 1)
    lo = np.minimum(np.floor(s).astype(int), len(_RAMP_RGB) - 2)
    frac = (s - lo)[:, None]
    return np.asarray(_RAMP_RGB[lo] * (1 - frac) + _RAMP_RGB[lo + 1] * frac, dtype=np.uint8)


def render_top_view(
    points_odom: FloatArray,
    path: Path | str,
    *,
    bounds_m: tuple[float, float, float, float] = HANGAR_BOUNDS_M,
    pixel_m: float = DEFAULT_PIXEL_M,
    z_range_m: tuple[float, float] = (0.0, 12.0),
    drop_above_m: float | None = 15.0,
    dot_px: int = 2,
) -> npt.NDArray[np.uint8]:
    """Draw points (N, 3) seen from above (x right, y up) into a PNG at ``path``.

    Points above ``drop_above_m`` (ceiling, trusses) are left out so they do not hide the
    scene; higher points are drawn over lower ones. Returns the image (H, W, 3).
    """
    pts = np.asarray(points_odom, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if drop_above_m is not None:
        pts = pts[pts[:, 2] <= drop_above_m]
    x_min, x_max, y_min, y_max = bounds_m
    width = round((x_max - x_min) / pixel_m)
    height = round((y_max - y_min) / pixel_m)
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = BACKGROUND_RGB
    pts = pts[np.argsort(pts[:, 2])]
    col = np.floor((pts[:, 0] - x_min) / pixel_m).astype(int)
    row = np.floor((y_max - pts[:, 1]) / pixel_m).astype(int)
    colours = height_colours(pts[:, 2], *z_range_m)
    for dr in range(dot_px):
        for dc in range(dot_px):
            r, c = row + dr, col + dc
            inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
            image[r[inside], c[inside]] = colours[inside]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, optimize=True)
    return image


def render_orbit_overview(
    path: Path | str, seed: int = 0, every_s: float = 3.0
) -> npt.NDArray[np.uint8]:
    """The README picture: one sweep every ``every_s`` over one orbit loop, from above."""
    sim = HangarSimulator(SCENARIOS["orbit"], seed)
    starts = np.arange(0.0, sim.trajectory.period_s, every_s)
    points = np.concatenate([sim.sweep_points_odom(float(t)) for t in starts])
    return render_top_view(points, path, dot_px=1)
