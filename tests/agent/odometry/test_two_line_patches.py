"""Two-line plane patches (the line on one side has no return): two parallel scan lines always
span a plane, so one across a corner is refused by the lines beyond it; a wall's is kept."""

from __future__ import annotations

import numpy as np

from agent.odometry.organized import _patch_planes, _summed_moments

BEAMS = 9
Z_M = np.linspace(-0.4, 0.4, BEAMS)


def _grid(lines_xy: list[tuple[float, float] | None]) -> np.ndarray:
    """Vertical scan lines (scans, beams, 3) at the given (x, y); None: a line with no return."""
    grid = np.full((len(lines_xy), BEAMS, 3), np.nan)
    for s, xy in enumerate(lines_xy):
        if xy is not None:
            grid[s, :, 0], grid[s, :, 1], grid[s, :, 2] = xy[0], xy[1], Z_M
    return grid


def _plane_at(grid: np.ndarray, scan: int) -> tuple[bool, np.ndarray]:
    ok, normal = _patch_planes(_summed_moments(grid), BEAMS, np.array([scan * BEAMS + BEAMS // 2]))
    return bool(ok[0]), normal[0]


def test_a_two_line_patch_across_a_corner_is_refused() -> None:
    # line 1 on the front face (x = 5), lines 2-4 on the side face (y = 1): the patch of line 1
    # is lines 1 and 2 only, and their plane is at ~56° to both faces.
    grid = _grid([None, (5.0, 0.8), (5.3, 1.0), (5.6, 1.0), (5.9, 1.0)])
    ok, _ = _plane_at(grid, 1)
    assert not ok
    # the side face's own patches (three lines on one face) are good planes, normal along y
    ok, normal = _plane_at(grid, 3)
    assert ok and abs(normal[1]) > 0.999


def test_a_walls_two_line_patch_is_kept() -> None:
    grid = _grid([None, (5.0, 0.3), (5.0, 0.6), (5.0, 0.9), (5.0, 1.2)])
    ok, normal = _plane_at(grid, 1)
    assert ok and abs(normal[0]) > 0.999
    # and at the sweep's first line, with the line before it outside the grid
    ok, normal = _plane_at(grid[1:], 0)
    assert ok and abs(normal[0]) > 0.999


def test_two_lines_with_nothing_beyond_them_are_kept() -> None:
    # nothing tells whether the two lines lie on one face: the patch is used, as before
    grid = _grid([None, (5.0, 0.8), (5.3, 1.0), None, None])
    ok, _ = _plane_at(grid, 1)
    assert ok


def test_the_corner_is_refused_from_either_side() -> None:
    # the same corner with the missing line after the patch instead of before it
    grid = _grid([(5.9, 1.0), (5.6, 1.0), (5.3, 1.0), (5.0, 0.8), None])
    ok, _ = _plane_at(grid, 3)
    assert not ok
