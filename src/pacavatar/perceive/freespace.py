"""Free space: where the Create 2 can be, from an occupancy grid.

A cell is traversable when it is known free and every occupied or unknown cell is farther than
the robot's radius plus a safety margin (configuration-space erosion of the free area by the
footprint disc, Lozano-Perez 1983), measured with the Euclidean distance transform
(``scipy.ndimage.distance_transform_edt``; :func:`free_space` finds the same cells by the erosion
itself, row by row, about three times cheaper). Unknown is never free. :func:`sample_free` draws
seeded points from that area for the perceptual growing neural gas.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pacavatar.perceive.slam.grid import OccupancyGrid

__all__ = ["FreeSpaceConfig", "clearance_map", "free_space", "sample_free"]


@dataclass(frozen=True)
class FreeSpaceConfig:
    """Footprint and thresholds. Defaults: the iRobot Create 2 (radius 0.17 m) with 5 cm margin."""

    robot_radius_m: float = 0.17
    safety_margin_m: float = 0.05
    free_max_percent: int = 25  # a cell with occupancy <= this (and >= 0) counts as free

    @property
    def clearance_m(self) -> float:
        return self.robot_radius_m + self.safety_margin_m


def free_space(grid: OccupancyGrid, config: FreeSpaceConfig | None = None) -> np.ndarray:
    """Boolean (h, w) mask, ``[iy, ix]`` as ``grid.data``: the robot's centre may be in the cell.

    Steps: (1) known-free cells ``0 <= data <= free_max_percent``; (2) distance (m) from every
    cell centre to the nearest non-free cell (occupied or unknown; outside the grid counts as
    unknown); (3) keep free cells whose distance exceeds the clearance.
    """
    cfg = config or FreeSpaceConfig()
    d = grid.data
    free = (d >= 0) & (d <= cfg.free_max_percent)
    passable = np.zeros(free.shape, dtype=bool)
    rows, cols = np.flatnonzero(free.any(axis=1)), np.flatnonzero(free.any(axis=0))
    if not rows.size:
        return passable
    # ``clearance_map(grid) > clearance_m`` without the distance transform: that holds where the
    # squared distance (cells) to the nearest non-free cell centre is at least k2, the least integer
    # whose distance passes the same test, (sqrt(k2) - 0.5) * resolution > clearance (the transform
    # is exact on integer squared distances, so this is the same cells). It is the free area eroded
    # by the disc of squared radius < k2, taken row by row: a cell passes when, for every row offset
    # dy with dy^2 < k2, the nearest non-free cell along that row is at least sqrt(k2 - dy^2) away.
    res, need = grid.resolution_m, cfg.clearance_m

    def passes(k: int) -> bool:
        return bool((math.sqrt(k) - 0.5) * res > need)

    k2 = max(1, int((max(need, 0.0) / res + 0.5) ** 2) - 2)  # (a free cell's distance is >= 1 cell)
    while k2 > 1 and passes(k2 - 1):
        k2 -= 1
    while not passes(k2):
        k2 += 1
    r = math.isqrt(k2 - 1)  # the largest |dy| with dy^2 < k2
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    sub = free[box]  # (padded into zeros: np.pad's general machinery cost a tenth of the whole)
    f = np.zeros((sub.shape[0] + 2 * (r + 1), sub.shape[1] + 2), dtype=bool)  # outside: not free
    f[r + 1 : r + 1 + sub.shape[0], 1:-1] = sub
    x = np.arange(f.shape[1])
    last = np.maximum.accumulate(np.where(f, -1, x), axis=1)  # nearest non-free at or left of x
    first = np.minimum.accumulate(np.where(f, f.shape[1], x)[:, ::-1], axis=1)[:, ::-1]  # ... right
    g = np.minimum(x - last, first - x)  # cells along the row to the nearest non-free one
    g2 = g * g
    h = f.shape[0] - 2 * (r + 1)
    ok = f[r + 1 : r + 1 + h].copy()
    for dy in range(-r, r + 1):
        ok &= g2[r + 1 + dy : r + 1 + dy + h] >= k2 - dy * dy
    passable[box] = ok[:, 1:-1]
    return passable


def clearance_map(grid: OccupancyGrid, config: FreeSpaceConfig | None = None, fill_holes_cells: int = 0) -> np.ndarray:
    """(h, w) float64 metres, ``[iy, ix]``: from each known-free cell's centre to the nearest
    non-free cell's edge (occupied, unknown or outside the grid); 0 on non-free cells. Steps (1)
    and (2) of :func:`free_space`; the waypoint planner checks segments against it.

    ``fill_holes_cells`` > 0: unknown or uncertain cells (occupancy -1, or between
    ``free_max_percent`` and 65) in holes of the free area that a closing with a square of
    ``2 * fill_holes_cells + 1`` cells fills count as free: the rays of a scan leave such
    specks unseen in floor that is plainly free around them. Occupied cells (>= 65) never do.
    """
    from scipy import ndimage  # (here: only the waypoint planner needs it; ~0.2 s of every session's imports)

    cfg = config or FreeSpaceConfig()
    d = grid.data
    free = (d >= 0) & (d <= cfg.free_max_percent)
    if fill_holes_cells > 0:
        k = 2 * int(fill_holes_cells) + 1
        closed = ndimage.binary_closing(free, structure=np.ones((k, k), dtype=bool), border_value=0)
        free = free | (closed & (d < 65))
    # (2) pad by one non-free cell so the grid border counts as unknown. Only the free cells' bounding
    # box is transformed: a non-free cell beyond the pad ring around it is never the nearest (the ring
    # cell nearest to it along the way is as near), so the distances are those of the whole grid.
    dist_cells = np.zeros(free.shape)
    rows, cols = np.flatnonzero(free.any(axis=1)), np.flatnonzero(free.any(axis=0))
    if rows.size:
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        padded = np.pad(free[box], 1, constant_values=False)
        dist_cells[box] = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    # distance_transform_edt measures to the nearest non-free cell *centre*; the obstacle's
    # edge is half a cell closer.
    dist_m: np.ndarray = np.where(free, (dist_cells - 0.5) * grid.resolution_m, 0.0)
    return dist_m


def sample_free(
    grid: OccupancyGrid,
    n: int,
    rng: np.random.Generator,
    config: FreeSpaceConfig | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """``n`` points (n, 2) in world metres drawn uniformly from the traversable area: a random
    traversable cell, then a uniform position inside it. ``mask`` defaults to
    :func:`free_space`; raises ``ValueError`` if no cell is traversable."""
    m = free_space(grid, config) if mask is None else mask
    # ``np.nonzero(m)``'s two index arrays from the flat indices (row-major: the same order), cheaper
    # on a map's grid than nonzero's own per-dimension pass (~0.1 ms a map)
    iy, ix = np.divmod(np.flatnonzero(m), m.shape[1])
    if len(ix) == 0:
        raise ValueError("no traversable cell in the grid")
    k = rng.integers(0, len(ix), size=n)
    u = rng.random((n, 2))
    res = grid.resolution_m
    x = grid.origin_xy[0] + (ix[k] + u[:, 0]) * res
    y = grid.origin_xy[1] + (iy[k] + u[:, 1]) * res
    return np.stack([x, y], axis=1)
