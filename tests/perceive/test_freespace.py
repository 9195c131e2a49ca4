"""Free space: erosion by the Create 2 footprint, unknown never free, seeded samples."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.perceive.freespace import FreeSpaceConfig, clearance_map, free_space, sample_free
from pacavatar.perceive.slam.grid import OccupancyGrid


def _room(res: float = 0.02) -> OccupancyGrid:
    """A 2 m x 2 m free room with 0.1 m walls, unknown outside, a pillar in the middle."""
    n = int(round(2.4 / res))
    d = np.full((n, n), -1, dtype=np.int8)
    w = int(round(0.1 / res))
    inner = slice(int(round(0.2 / res)), n - int(round(0.2 / res)))
    d[inner, inner] = 0
    lo, hi = int(round(0.1 / res)), n - int(round(0.1 / res))
    d[lo : lo + w, lo:hi] = 100
    d[hi - w : hi, lo:hi] = 100
    d[lo:hi, lo : lo + w] = 100
    d[lo:hi, hi - w : hi] = 100
    c = n // 2
    d[c - 2 : c + 2, c - 2 : c + 2] = 100
    return OccupancyGrid(d, res, (-1.2, -1.2))


def test_erosion_by_footprint_and_margin() -> None:
    g = _room()
    cfg = FreeSpaceConfig(robot_radius_m=0.17, safety_margin_m=0.05)
    m = free_space(g, cfg)
    xy = g.cell_centers_xy(*np.nonzero(m)[::-1])
    # wall inner faces are at |x| = 1.0 m, the pillar spans |x|,|y| <= 0.04 m
    assert np.abs(xy).max() <= 1.0 - 0.22 + 1e-9
    assert np.abs(xy).max() > 1.0 - 0.22 - 0.03
    r = np.hypot(xy[:, 0], xy[:, 1])
    assert r.min() > 0.22  # the pillar's clearance disc is empty
    # a bigger robot has strictly less room
    m2 = free_space(g, FreeSpaceConfig(robot_radius_m=0.3, safety_margin_m=0.05))
    assert (m2 & ~m).sum() == 0 and m2.sum() < m.sum()


def test_unknown_is_not_free_and_border_counts_as_unknown() -> None:
    d = np.zeros((50, 50), dtype=np.int8)
    d[:, 25:] = -1
    g = OccupancyGrid(d, 0.02, (0.0, 0.0))
    m = free_space(g, FreeSpaceConfig(0.1, 0.0))
    assert not m[:, 25:].any()
    cols = np.nonzero(m.any(axis=0))[0]
    rows = np.nonzero(m.any(axis=1))[0]
    assert cols.max() < 25 - 5 and cols.min() >= 5 and rows.min() >= 5


def test_sample_free_is_seeded_and_inside_free_space() -> None:
    g = _room()
    m = free_space(g)
    a = sample_free(g, 500, np.random.default_rng(1))
    b = sample_free(g, 500, np.random.default_rng(1))
    assert a.shape == (500, 2) and np.array_equal(a, b)
    ij = g.world_to_cell(a)
    assert m[ij[:, 1], ij[:, 0]].all()
    assert not np.array_equal(a, sample_free(g, 500, np.random.default_rng(2)))


def test_sample_free_raises_without_free_cells() -> None:
    g = OccupancyGrid(np.full((10, 10), -1, dtype=np.int8), 0.05, (0.0, 0.0))
    with pytest.raises(ValueError):
        sample_free(g, 3, np.random.default_rng(0))


def test_clearance_of_the_free_cells_box_is_the_whole_grids() -> None:
    """The distance transform runs on the free cells' bounding box only: the same distances as a
    transform of the whole padded grid, for free areas anywhere (corners, edges, none, several)."""
    from scipy import ndimage

    rng = np.random.default_rng(4)
    cfg = FreeSpaceConfig()
    values = np.array([0, 10, 50, 100, -1], dtype=np.int8)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        d = np.full((h, w), -1, dtype=np.int8)
        y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
        y1, x1 = int(rng.integers(y0, h + 1)), int(rng.integers(x0, w + 1))
        d[y0:y1, x0:x1] = rng.choice(values, size=(y1 - y0, x1 - x0), p=[0.6, 0.1, 0.1, 0.1, 0.1])
        grid = OccupancyGrid(d, 0.05, (0.0, 0.0))
        free = (d >= 0) & (d <= cfg.free_max_percent)
        whole = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]
        assert np.array_equal(clearance_map(grid, cfg), np.where(free, (whole - 0.5) * 0.05, 0.0))


def test_free_space_is_the_clearance_map_over_the_clearance_cell_for_cell() -> None:
    """``free_space`` (a row-wise erosion, no distance transform) marks exactly the cells whose
    ``clearance_map`` exceeds the clearance, on random grids of free, uncertain, occupied and
    unknown cells, for footprints from none to several cells and three resolutions."""
    rng = np.random.default_rng(0)
    passed = 0
    for i in range(300):
        h, w = rng.integers(1, 60, 2)
        p = rng.dirichlet([6, 1, 1, 1, 1])
        data = rng.choice([0, 10, 30, 100, -1], size=(h, w), p=p).astype(np.int8)
        res = float(rng.choice([0.01, 0.05, 0.1]))
        cfg = FreeSpaceConfig(robot_radius_m=float(rng.uniform(0, 0.4)), safety_margin_m=float(rng.choice([0, 0.05])))
        grid = OccupancyGrid(data=data, resolution_m=res, origin_xy=(0.0, 0.0))
        want = clearance_map(grid, cfg) > cfg.clearance_m
        assert np.array_equal(free_space(grid, cfg), want), i
        passed += int(want.any())
    assert passed > 50  # (most grids have traversable cells, so the erosion's edges are checked)
