"""Online SLAM on synthetic worlds: tracking, skipped scans, loop closure on a drifting loop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pacavatar import msgs
from pacavatar.perceive.slam import OccupancyGrid, Slam, SlamConfig
from pacavatar.perceive.slam.geometry import compose, relative
from pacavatar.perceive.slam.testing import loop_world_walls, make_scan, room_walls


def _odom(t: float, p: np.ndarray) -> msgs.Odometry:
    return msgs.Odometry(t, float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0)


def test_tracks_a_circle_in_a_room_with_biased_odometry() -> None:
    walls = room_walls()
    rng = np.random.default_rng(0)
    slam = Slam(SlamConfig())
    odo = None
    prev = None
    errs, odo_errs = [], []
    for k in range(150):
        a = 2 * math.pi * k / 150
        true = np.array([2.0 * math.cos(a), 1.5 * math.sin(a) - 0.5, a + math.pi / 2])
        if prev is None:
            odo = true.copy()
        else:
            d = relative(prev, true)
            odo = compose(odo, d * np.array([1.05, 1.05, 1.0]) + np.array([0.0, 0.0, 0.01]))
        prev = true
        p = slam.update(make_scan(walls, true, k / 7, noise_m=0.01, rng=rng), _odom(k / 7, odo))
        assert isinstance(p, msgs.Pose2D) and p.t_s == pytest.approx(k / 7)
        errs.append(math.hypot(p.x_m - true[0], p.y_m - true[1]))
        odo_errs.append(math.hypot(odo[0] - true[0], odo[1] - true[1]))
    assert max(errs) < 0.06
    assert odo_errs[-1] > 0.5  # the odometry alone is far off
    tr = slam.trajectory()
    assert tr.shape == (150, 4)
    assert slam.pose.x_m == pytest.approx(tr[-1, 1])
    occ = slam.occupancy()
    assert isinstance(occ, OccupancyGrid) and occ.data.dtype == np.int8
    # the room's walls are in the map: the wall x = 4 m is occupied (in one of the two cells
    # that share the edge at x = 4.00), the room's middle free
    ys = np.linspace(-1.5, 1.5, 7)
    a = occ.world_to_cell(np.array([[3.975, y] for y in ys]))
    b = occ.world_to_cell(np.array([[4.025, y] for y in ys]))
    on_wall = (occ.data[a[:, 1], a[:, 0]] == 100) | (occ.data[b[:, 1], b[:, 0]] == 100)
    assert on_wall.sum() >= 6
    mid = occ.world_to_cell(np.array([[0.0, y] for y in ys]))
    assert (occ.data[mid[:, 1], mid[:, 0]] == 0).all()
    st = slam.stats()
    assert st["updates"] == 150 and st["skipped_invalid_scans"] == 0 and st["submaps"] >= 2


def test_all_invalid_scans_are_skipped_and_counted() -> None:
    slam = Slam()
    walls = room_walls()
    good = make_scan(walls, np.zeros(3), 0.0)
    slam.update(good, _odom(0.0, np.zeros(3)))
    bad = dataclasses.replace(good, t_s=0.1, ranges_m=np.full(len(good.ranges_m), np.nan, dtype=np.float32))
    far = dataclasses.replace(good, t_s=0.2, ranges_m=np.full(len(good.ranges_m), np.inf, dtype=np.float32))
    p = slam.update(bad, _odom(0.1, np.array([0.1, 0.0, 0.0])))
    slam.update(far, _odom(0.2, np.array([0.2, 0.0, 0.0])))
    assert slam.skipped_scans == 2 and slam.stats()["skipped_invalid_scans"] == 2
    assert p.x_m == pytest.approx(0.1)  # dead reckoning through the gap
    assert slam.trajectory().shape == (1, 4)


def test_motion_filter_keeps_one_node_when_standing_still() -> None:
    """Standing still: one node; the estimate stays within about half a cell (the bilinear
    interpolation's bias) of the truth. The room is moved off the cell lattice, as real walls are."""
    slam = Slam(SlamConfig(max_node_interval_s=100.0, min_travel_m=0.1))
    walls = room_walls() + np.array([0.0123, 0.0371, 0.0123, 0.0371])
    rng = np.random.default_rng(5)
    for k in range(20):
        slam.update(make_scan(walls, np.zeros(3), k * 0.1, noise_m=0.005, rng=rng), _odom(k * 0.1, np.zeros(3)))
    assert slam.stats()["nodes"] == 1 and slam.trajectory().shape == (20, 4)
    assert np.abs(slam.trajectory()[:, 1:3]).max() < 0.035
    # time alone makes a node after max_node_interval_s
    slam2 = Slam(SlamConfig(max_node_interval_s=0.5, min_travel_m=0.1))
    for k in range(20):
        slam2.update(make_scan(walls, np.zeros(3), k * 0.1), _odom(k * 0.1, np.zeros(3)))
    assert slam2.stats()["nodes"] == 4


def _loop_path(step_m: float = 0.1) -> np.ndarray:
    corners = [(-8.8, -4.8), (8.8, -4.8), (8.8, 4.8), (-8.8, 4.8), (-8.8, -4.8), (-4.0, -4.8)]
    out = []
    for (x0, y0), (x1, y1) in zip(corners[:-1], corners[1:]):
        n = int(math.hypot(x1 - x0, y1 - y0) / step_m)
        th = math.atan2(y1 - y0, x1 - x0)
        out += [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, th) for k in range(n)]
    return np.array(out)


@pytest.fixture(scope="module")
def drifting_loop():
    """Scans around a corridor loop and odometry with 2 % scale error and 1 deg/m drift."""
    walls = loop_world_walls()
    truth = _loop_path()
    rng = np.random.default_rng(1)
    odo = [truth[0].copy()]
    for k in range(1, len(truth)):
        d = relative(truth[k - 1], truth[k])
        dist = math.hypot(d[0], d[1])
        d = d * np.array([1.02, 1.02, 1.0]) + np.array([0.0, 0.0, math.radians(1.0) * dist])
        odo.append(compose(odo[-1], d + rng.normal(0, [0.005, 0.005, 0.002])))
    scans = [make_scan(walls, p, k * 0.14, n_rays=360, noise_m=0.02, rng=rng) for k, p in enumerate(truth)]
    return truth, np.array(odo), scans


def _run(loop_closure: bool, data) -> tuple[float, Slam]:
    truth, odo, scans = data
    slam = Slam(dataclasses.replace(SlamConfig(), loop_closure=loop_closure))
    for k, s in enumerate(scans):
        slam.update(s, _odom(s.t_s, odo[k]))
    slam.finish()
    tr = slam.trajectory()
    return math.hypot(tr[-1, 1] - truth[-1, 0], tr[-1, 2] - truth[-1, 1]), slam


@pytest.mark.slow
def test_loop_closure_reduces_end_point_error(drifting_loop) -> None:
    truth, odo, _ = drifting_loop
    odo_err = math.hypot(odo[-1, 0] - truth[-1, 0], odo[-1, 1] - truth[-1, 1])
    err_open, s_open = _run(False, drifting_loop)
    err_closed, s_closed = _run(True, drifting_loop)
    assert odo_err > 2.0
    assert s_open.stats()["loop_closures"] == 0 and s_closed.stats()["loop_closures"] > 0
    assert s_closed.stats()["optimizations"] > 0
    print(f"end-point error: odometry {odo_err:.3f} m, open {err_open:.3f} m, closed {err_closed:.3f} m")
    assert err_closed < 0.75 * err_open
    assert err_closed < 0.1
