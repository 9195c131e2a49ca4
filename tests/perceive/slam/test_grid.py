"""Log-odds grid: ray updates, growth, ROS conventions."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.perceive.slam.grid import LogOddsGrid, OccupancyGrid, logit


def _grid() -> LogOddsGrid:
    return LogOddsGrid(resolution_m=0.1, p_hit=0.7, p_miss=0.4, grow_margin_m=1.0)


def test_ray_marks_free_cells_and_occupied_end() -> None:
    g = _grid()
    g.insert_rays(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.array([True]))
    cells = np.floor(g.to_cells(np.array([[0.05 + 0.1 * k, 0.05] for k in range(11)]))).astype(int)
    lo = g.logodds[cells[:, 1], cells[:, 0]]
    assert np.allclose(lo[:10], logit(0.4))  # the 10 cells before the end are free once
    assert lo[10] == pytest.approx(logit(0.7))  # the end cell is a hit
    # a cell off the ray is untouched
    off = np.floor(g.to_cells(np.array([[0.55, 0.35]]))).astype(int)[0]
    assert g.logodds[off[1], off[0]] == 0.0
    assert g.prob[cells[10, 1], cells[10, 0]] == pytest.approx(0.7, abs=1e-6)


def test_each_cell_updated_once_per_scan_and_hit_wins() -> None:
    g = _grid()
    origin = np.array([0.05, 0.05])
    # Two rays: one ends at (1.05, 0.05), the other passes through that cell to (2.05, 0.05).
    g.insert_rays(origin, np.array([[1.05, 0.05], [2.05, 0.05]]), np.array([True, True]))
    c = np.floor(g.to_cells(np.array([[1.05, 0.05], [0.55, 0.05]]))).astype(int)
    assert g.logodds[c[0, 1], c[0, 0]] == pytest.approx(logit(0.7))
    assert g.logodds[c[1, 1], c[1, 0]] == pytest.approx(logit(0.4))  # once, not twice


def test_repeated_scans_clamp_log_odds() -> None:
    g = LogOddsGrid(0.1, p_hit=0.9, p_miss=0.2, p_min=0.12, p_max=0.97)
    for _ in range(50):
        g.insert_rays(np.array([0.05, 0.05]), np.array([[0.55, 0.05]]), np.array([True]))
    assert g.prob.max() == pytest.approx(0.97, abs=1e-5)
    assert g.prob[g.logodds < 0].min() == pytest.approx(0.12, abs=1e-5)


def test_no_return_ray_only_frees() -> None:
    g = _grid()
    g.insert_rays(np.array([0.05, 0.05]), np.array([[0.05, 1.05]]), np.array([False]))
    assert (g.logodds <= 0).all() and (g.logodds < 0).sum() == 11


def test_growth_keeps_content_on_the_same_lattice() -> None:
    g = _grid()
    g.insert_rays(np.array([0.05, 0.05]), np.array([[0.55, 0.05]]), np.array([True]))
    hit_world = g.origin_xy + (np.argwhere(g.logodds > 0)[0][::-1] + 0.5) * g.resolution_m
    g.insert_rays(np.array([0.05, 0.05]), np.array([[-5.05, 7.05]]), np.array([True]))
    assert g.origin_xy[0] <= -5.05 and g.origin_xy[1] + g.shape[0] * 0.1 > 7.05
    c = np.floor(g.to_cells(hit_world[None])).astype(int)[0]
    assert g.logodds[c[1], c[0]] == pytest.approx(logit(0.7))
    assert (g.logodds > 0).sum() == 2


def test_to_occupancy_ros_values() -> None:
    g = _grid()
    for _ in range(5):
        g.insert_rays(np.array([0.05, 0.05]), np.array([[1.05, 0.05]]), np.array([True]))
    occ = g.to_occupancy()
    assert isinstance(occ, OccupancyGrid) and occ.data.dtype == np.int8
    assert set(np.unique(occ.data)) == {-1, 0, 100}
    ij = occ.world_to_cell(np.array([[1.05, 0.05], [0.5, 0.05], [0.5, 0.9]]))
    assert occ.data[ij[0, 1], ij[0, 0]] == 100
    assert occ.data[ij[1, 1], ij[1, 0]] == 0
    assert occ.data[ij[2, 1], ij[2, 0]] == -1
    assert np.allclose(occ.cell_centers_xy(ij[:1, 0], ij[:1, 1]), [[1.05, 0.05]])
