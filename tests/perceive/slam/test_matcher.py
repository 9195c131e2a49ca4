"""Scan matching on a synthetic room: known offsets are recovered."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.perceive.slam import matcher
from pacavatar.perceive.slam.geometry import compose, transform_points
from pacavatar.perceive.slam.grid import LogOddsGrid
from pacavatar.perceive.slam.testing import make_scan, room_walls


def _points(pose: np.ndarray, n_rays: int = 720) -> np.ndarray:
    s = make_scan(room_walls(), pose, 0.0, n_rays=n_rays)
    ok = np.isfinite(s.ranges_m)
    a = s.angles_rad[ok]
    r = s.ranges_m[ok].astype(np.float64)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


@pytest.fixture(scope="module")
def room_grid() -> LogOddsGrid:
    g = LogOddsGrid(0.05, p_hit=0.7, p_miss=0.4)
    for pose in ([0.0, 0.0, 0.0], [1.5, -1.0, 1.0], [-2.0, 1.5, -2.0], [2.8, 1.8, 0.5]):
        p = np.array(pose)
        pts = _points(p)
        for _ in range(3):
            g.insert_rays(p[:2], transform_points(p, pts), np.ones(len(pts), bool))
    return g


def _err(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return math.hypot(a[0] - b[0], a[1] - b[1]), abs(math.remainder(a[2] - b[2], 2 * math.pi))


@pytest.mark.parametrize("offset", [(0.08, -0.06, 0.05), (-0.11, 0.04, -0.09), (0.0, 0.12, 0.12)])
def test_correlative_then_gauss_newton_recovers_offset(room_grid: LogOddsGrid, offset) -> None:
    true = np.array([0.4, -0.3, 0.7])
    pts = matcher.voxel_filter(_points(true), 0.05)
    guess = compose(true, np.array(offset))
    g = room_grid
    before = _err(guess, true)
    c = matcher.correlative_match(g.prob, g.origin_xy, g.resolution_m, pts, guess, 0.2, math.radians(10))
    r = matcher.refine(g.prob, g.origin_xy, g.resolution_m, pts, c.pose, 20, 0.0, 0.0)
    et, er = _err(r.pose, true)
    assert before[0] > 0.05
    assert et < 0.015 and er < math.radians(0.5)
    assert r.score > 0.6


def test_branch_and_bound_finds_large_offset_and_matches_brute_force(room_grid: LogOddsGrid) -> None:
    true = np.array([-1.0, 0.5, -0.4])
    pts = matcher.voxel_filter(_points(true), 0.1)
    guess = compose(true, np.array([0.6, -0.45, math.radians(12)]))
    g = room_grid
    pre = matcher.PrecomputedGrid(g.prob, g.origin_xy, g.resolution_m, 6)
    bb = matcher.branch_and_bound_match(pre, pts, guess, 0.8, math.radians(15), 0.3)
    assert bb is not None
    et, er = _err(bb.pose, true)
    assert et < 0.06 and er < math.radians(1.5)
    # The bound is exact: brute force over the same window finds the same score.
    u8 = pre.levels[0].astype(np.float64) / 255.0
    bf = matcher.correlative_match(u8, g.origin_xy, g.resolution_m, pts, guess, 0.8, math.radians(15))
    assert bb.score == pytest.approx(bf.score, abs=1e-6)


def test_branch_and_bound_rejects_below_min_score(room_grid: LogOddsGrid) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-3, 3, size=(150, 2))  # a scan of nothing in this room
    g = room_grid
    pre = matcher.PrecomputedGrid(g.prob, g.origin_xy, g.resolution_m, 6)
    assert matcher.branch_and_bound_match(pre, pts, np.zeros(3), 0.5, 0.2, 0.9) is None


def test_voxel_filter_keeps_one_point_per_cell() -> None:
    pts = np.array([[0.01, 0.01], [0.02, 0.03], [0.31, 0.0], [0.33, 0.04]])
    out = matcher.voxel_filter(pts, 0.1)
    assert out.tolist() == [[0.01, 0.01], [0.31, 0.0]]


def test_the_search_orders_candidates_as_numpys_argsort_in_numba_ties_included():
    """``argsort_int64`` replaces ``np.argsort`` in the branch-and-bound search (a cheaper compile):
    the same permutation as numba's quicksort argsort, ties included (the DFS explores equal bounds
    in that order, so a different tie order could pick another equal-score pose)."""
    import numba

    from pacavatar.perceive.slam import _kernels

    @numba.njit
    def numba_argsort(a):
        return np.argsort(a)

    rng = np.random.default_rng(7)
    for n in [*range(0, 40), 100, 1000, 5000]:
        for hi in (1, 3, 50, 10**9):
            a = rng.integers(0, hi, n).astype(np.int64)
            for arr in (a, np.sort(a), np.sort(a)[::-1].copy()):
                assert np.array_equal(_kernels.argsort_int64(arr), numba_argsort(arr)), (n, hi)
