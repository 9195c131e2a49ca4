"""World: determinism for a seed, reset, events, the true occupancy grid, free points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.msgs import Event, Pose2D
from pacavatar.world.scenario import load_scenario
from pacavatar.world.world import World, WorldConfig

from .conftest import make_scenario


def drive_session(w: World, n: int = 300) -> None:
    for k in range(n):
        w.body.drive_pwm(150 + (k % 40), 140 - (k % 25))
        w.step(0.02)


def snapshot(w: World):
    return (w.body.s.copy(), w.lidar_body.scan(w.t_s).ranges_m.copy(), w.render_camera())


def test_same_seed_same_everything():
    sc = load_scenario(None)
    a, b = World(sc, seed=11), World(sc, seed=11)
    drive_session(a)
    drive_session(b)
    sa, sb = snapshot(a), snapshot(b)
    np.testing.assert_array_equal(sa[0], sb[0])
    np.testing.assert_array_equal(sa[1], sb[1])
    np.testing.assert_array_equal(sa[2], sb[2])


def test_different_seed_different_noise_same_physics_without_slip():
    sc = load_scenario(None)
    a, b = World(sc, seed=1), World(sc, seed=2)
    drive_session(a)
    drive_session(b)
    # the true motion does not depend on the noise; the encoders, lidar and camera do
    assert a.pose() == b.pose()
    assert a.body.encoder_counts != b.body.encoder_counts
    sa, sb = snapshot(a), snapshot(b)
    assert not np.array_equal(np.nan_to_num(sa[1]), np.nan_to_num(sb[1]))
    assert not np.array_equal(sa[2], sb[2])


def test_a_repeat_is_the_same_world_with_new_noise_and_repeat_0_is_the_seed():
    sc = load_scenario(None)
    a, z, r = World(sc, seed=5), World(sc, seed=5, repeat=0), World(sc, seed=5, repeat=1)
    for w in (a, z, r):
        drive_session(w)
    sa, sz, sr = snapshot(a), snapshot(z), snapshot(r)
    for x, y in zip(sa, sz):
        np.testing.assert_array_equal(x, y)
    assert a.pose() == r.pose()  # the same course and physics; only the noise differs
    assert a.body.encoder_counts != r.body.encoder_counts
    assert not np.array_equal(np.nan_to_num(sa[1]), np.nan_to_num(sr[1]))
    assert not np.array_equal(sa[2], sr[2])
    first = r.body.encoder_counts
    r.reset(seed=5)  # a reset keeps the session's repeat
    drive_session(r)
    assert r.body.encoder_counts == first


def test_reset_restores_the_start_and_reseeds():
    sc = load_scenario(None)
    w = World(sc, seed=4)
    drive_session(w, 100)
    first = w.body.encoder_counts
    p0 = w.reset(seed=4)
    assert isinstance(p0, Pose2D) and p0.t_s == 0.0
    assert (p0.x_m, p0.y_m, p0.theta_rad) == sc.start_xy_theta
    assert w.t_s == 0.0 and w.body.encoder_counts == (0, 0) and w.collisions == 0
    drive_session(w, 100)
    assert w.body.encoder_counts == first


def test_step_time_is_exact_and_physics_spans_substeps():
    w = World(load_scenario(None), WorldConfig(physics_rate_hz=200.0))
    for _ in range(3000):
        w.step(0.004)  # not a multiple of the 5 ms physics step
    assert w.t_s == 12.0  # whole microseconds inside, as SimClock: no drift
    # one long step and many short ones integrate the same motion (exact arcs and lag)
    a = World(load_scenario(None), seed=1)
    b = World(load_scenario(None), seed=1)
    a.body.drive_pwm(200, 150)
    b.body.drive_pwm(200, 150)
    a.step(0.9)  # 180 steps of 5 ms
    for _ in range(250):
        b.step(0.0036)  # 250 steps of 3.6 ms: from rest both wheels' speed ratio is constant
    pa, pb = a.pose(), b.pose()
    # equal up to the battery voltage, which is held constant over each physics step
    assert (pa.x_m, pa.y_m, pa.theta_rad) == pytest.approx((pb.x_m, pb.y_m, pb.theta_rad), abs=1e-5)
    with pytest.raises(ValueError):
        a.step(-0.1)


def test_events_drain_and_carry_positions():
    sc = make_scenario(start={"x_m": 19.0, "y_m": 10.0, "theta_deg": 0.0})
    w = World(sc)
    w.body.drive_pwm(200, 200)
    w.step(5.0)
    ev = w.events()
    assert [e.kind for e in ev] == ["world.collision"]
    assert isinstance(ev[0], Event) and ev[0].source == "world"
    assert 0.0 < ev[0].t_s < 5.0
    assert ev[0].data["x_m"] == pytest.approx(19.83, abs=1e-3)
    assert ev[0].data["count"] == 1
    assert w.events() == []


def test_occupancy_grid_marks_walls_obstacles_and_outside():
    sc = load_scenario(None)
    w = World(sc)
    grid, (x0, y0), res = w.occupancy_grid(0.05)
    assert grid.dtype == np.uint8 and set(np.unique(grid)) <= {0, 100}

    def cell(x, y):
        return grid[int((y - y0) / res), int((x - x0) / res)]

    assert cell(1.0, 1.0) == 0  # open floor
    assert cell(2.8, 1.7) == 100  # the table
    assert cell(4.1, 2.0) == 100  # the plant pot
    assert cell(3.0, 0.0) == 100  # the south wall
    assert cell(3.0, -0.3) == 100  # outside the room
    assert cell(5.0, -0.3) == 0  # inside the doorway alcove
    free_frac = np.mean(grid == 0)
    area = 6 * 5 + 0.8 * 0.5 - 1.2 * 0.8 - math.pi * 0.04 - 0.35 * 1.4 - math.pi * 0.22**2
    assert free_frac * grid.size * res**2 == pytest.approx(area, rel=0.08)


def test_free_points_are_where_the_robot_fits():
    sc = load_scenario(None)
    w = World(sc)
    pts = w.free_points(500, np.random.default_rng(0))
    assert pts.shape == (500, 2)
    assert np.all(sc.inside_room(pts[:, 0], pts[:, 1]))
    assert np.all(sc.clearance_m(pts[:, 0], pts[:, 1]) >= 0.17 + 0.05)
    again = w.free_points(500, np.random.default_rng(0))
    np.testing.assert_array_equal(pts, again)
    assert pts[:, 0].min() < 1.0 and pts[:, 0].max() > 5.0  # spread over the room
    with pytest.raises(ValueError, match="no free floor"):
        w.free_points(10, np.random.default_rng(0), robot_radius_m=3.0)


def test_following_the_line_by_ground_truth_scores_near_zero():
    """The Line helper scores: a robot steered along the line (here by ground truth, as a
    test-only controller) stays within a few cm of it all the way round."""
    sc = load_scenario(None)
    w = World(sc, WorldConfig(), seed=0)
    line = w.line
    worst = 0.0
    lats = []
    s_travel = 0.0
    s_prev = line.project(w.pose().x_m, w.pose().y_m)[0]
    for _ in range(int(90 / 0.02)):
        p = w.pose()
        s, lat, tan = line.project(p.x_m, p.y_m)
        worst = max(worst, abs(lat))
        lats.append(abs(lat))
        ds = math.remainder(s - s_prev, line.length_m)
        s_travel += ds
        s_prev = s
        err = math.remainder(tan - p.theta_rad, 2 * math.pi)
        i = int(np.searchsorted(line.cum_s, s)) % len(line.points)
        turn = 200 * line.curvature_1pm[i] * 0.1175 + 300 * err - 600 * lat
        w.body.drive_direct(int(200 + turn), int(200 - turn))
        w.step(0.02)
        if s_travel > line.length_m:
            break
    assert s_travel > line.length_m  # a full lap
    assert worst < 0.03
    assert np.mean(lats) < 0.005
    assert w.collisions == 0
