"""Gaze waypoints: the planner over the GNG and the free space, the follower, the projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.act.waypoint import (
    MPS_PER_PWM,
    PathFollower,
    Roadmap,
    plan_path,
    wheel_pwm,
)
from pacavatar.msgs import EventKind, OccupancyGrid
from pacavatar.nodes.operator import waypoint_driver
from pacavatar.perceive.attention import robot_to_map
from pacavatar.perceive.camera_model import CameraModel, CameraModelConfig
from pacavatar.perceive.freespace import FreeSpaceConfig, clearance_map

RES = 0.05


def room(wall_gap_y: tuple[float, float] | None = (1.6, 2.6)) -> OccupancyGrid:
    """A 4 m x 3 m room (origin at (0, 0)), walls round it, and a wall across at x = 2 m with a
    door between ``wall_gap_y`` (None: no door)."""
    h, w = int(3.0 / RES), int(4.0 / RES)
    d = np.zeros((h, w), dtype=np.int8)
    d[[0, -1], :] = 100
    d[:, [0, -1]] = 100
    ix = int(2.0 / RES)
    d[:, ix - 1 : ix + 1] = 100
    if wall_gap_y is not None:
        d[int(wall_gap_y[0] / RES) : int(wall_gap_y[1] / RES), ix - 1 : ix + 1] = 0
    return OccupancyGrid(data=d, resolution_m=RES, origin_xy=(0.0, 0.0))


def roadmap(grid: OccupancyGrid, nodes: np.ndarray | None = None, edges: np.ndarray | None = None) -> Roadmap:
    """The roadmap as the operator node builds it: the Create 2's footprint and margin."""
    fs = FreeSpaceConfig()
    return Roadmap(grid, clearance_map(grid, fs), fs.clearance_m, nodes, edges)


def gng_lattice(spacing: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """A GNG-like graph: a lattice over the room, each node joined to its 4 neighbours (also
    through the wall, as a GNG may join nodes across a thin wall: the planner must check)."""
    xs = np.arange(0.3, 3.8, spacing)
    ys = np.arange(0.3, 2.8, spacing)
    nodes = np.array([[x, y] for y in ys for x in xs])
    nx = len(xs)
    edges = []
    for k in range(len(nodes)):
        if (k + 1) % nx:
            edges.append((k, k + 1))
        if k + nx < len(nodes):
            edges.append((k, k + nx))
    return nodes, np.array(edges)


def path_clear(rm: Roadmap, path: np.ndarray) -> bool:
    return all(rm.segment_free(a, b, start_relax=(i == 0)) for i, (a, b) in enumerate(zip(path[:-1], path[1:])))


def test_straight_line_when_free() -> None:
    nodes, edges = gng_lattice()
    rm = roadmap(room(), nodes, edges)
    p = plan_path(rm, np.array([0.5, 0.8]), np.array([1.6, 1.5]))
    assert p.ok and p.via == "direct"
    assert len(p.path) == 2
    assert p.length_m == pytest.approx(math.hypot(1.1, 0.7))


def test_path_around_the_wall_through_the_door_over_the_gng() -> None:
    nodes, edges = gng_lattice()
    rm = roadmap(room(), nodes, edges)
    start, goal = np.array([1.0, 0.6]), np.array([3.0, 0.6])
    p = plan_path(rm, start, goal)
    assert p.ok and p.via == "gng", p.reason
    assert np.allclose(p.path[0], start) and np.allclose(p.path[-1], goal)
    assert path_clear(rm, p.path)
    # it goes through the door (y 1.6..2.6 at x = 2)
    legs = zip(p.path[:-1], p.path[1:])
    crossing = [a + (2.0 - a[0]) / (b[0] - a[0]) * (b - a) for a, b in legs if (a[0] - 2) * (b[0] - 2) < 0]
    assert len(crossing) == 1 and 1.6 + 0.22 <= crossing[0][1] <= 2.6 - 0.22
    assert 2.0 < p.length_m < 5.0


def test_no_path_through_walls() -> None:
    nodes, edges = gng_lattice()
    rm = roadmap(room(wall_gap_y=None), nodes, edges)  # the lattice has edges across the wall
    p = plan_path(rm, np.array([1.0, 0.6]), np.array([3.0, 0.6]))
    assert not p.ok and len(p.path) == 0
    assert "do not join" in p.reason


def test_no_path_into_an_obstacle_or_the_unknown() -> None:
    g = room()
    d = g.data.copy()
    d[:, int(3.5 / RES) :] = -1  # unexplored east end
    rm = roadmap(OccupancyGrid(d, RES, g.origin_xy), *gng_lattice())
    assert "free space" in plan_path(rm, np.array([2.5, 1.0]), np.array([3.8, 1.0])).reason
    assert "free space" in plan_path(rm, np.array([0.5, 0.5]), np.array([2.0, 0.5])).reason  # in the wall


def test_a_blocked_straight_line_without_gng_says_so() -> None:
    rm = roadmap(room())
    p = plan_path(rm, np.array([1.0, 0.6]), np.array([3.0, 0.6]))
    assert not p.ok and "no nodes" in p.reason


def test_start_near_a_wall_may_leave_it() -> None:
    rm = roadmap(room())
    p = plan_path(rm, np.array([0.5, 0.15]), np.array([0.5, 1.2]))  # 10 cm from the south wall
    assert p.ok and p.via == "direct"


def test_projection_round_trip_and_into_the_map() -> None:
    cam = CameraModel()
    u, v = np.array([0.1, 0.5, 0.9, 0.3]), np.array([0.6, 0.75, 0.95, 0.99])
    x, y = cam.image_to_ground(u, v)
    assert np.isfinite(x).all() and (x > 0.1).all()
    u2, v2 = cam.ground_to_image(x, y)
    assert np.allclose(u2, u, atol=1e-9) and np.allclose(v2, v, atol=1e-9)
    xc, yc = cam.image_to_ground(0.5, 0.75)
    assert abs(float(yc)) < 0.01  # the centre column looks straight ahead
    level = CameraModel(CameraModelConfig(tilt_down_deg=10.0))  # a camera that sees the horizon
    assert not np.isfinite(level.image_to_ground(0.5, 0.1)[0])  # above it
    assert np.isfinite(level.image_to_ground(0.5, 0.9)[0])
    # into the map: robot at (1, 2) facing +y, a point ahead lies at larger y
    m = robot_to_map((1.0, 2.0, math.pi / 2), float(xc), float(yc))
    assert m[0] == pytest.approx(1.0, abs=0.01) and m[1] == pytest.approx(2.0 + float(xc))


def simulate(follower: PathFollower, pose: tuple[float, float, float], seconds: float, dt: float = 0.02):
    x, y, th = pose
    cfg = follower.config
    for _ in range(int(seconds / dt)):
        c = follower.step(x, y, th)
        assert abs(c.v_mps) <= cfg.max_speed_mps + 1e-9 and abs(c.w_radps) <= cfg.max_turn_radps + 1e-9
        if c.done:
            return (x, y, th), True
        x += c.v_mps * math.cos(th) * dt
        y += c.v_mps * math.sin(th) * dt
        th += c.w_radps * dt
    return (x, y, th), False


def test_follower_reaches_the_goal_of_a_bent_path_within_the_tolerance() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.2]])
    f = PathFollower(path)
    (x, y, _), done = simulate(f, (0.0, 0.0, math.pi), 40.0)  # starts facing away
    assert done
    assert math.hypot(x - 2.0, y - 1.2) <= f.config.goal_tolerance_m


def test_wheel_pwm_keeps_the_arc_within_the_limit() -> None:
    r, left = wheel_pwm(0.2, 0.0, 160)
    assert r == pytest.approx(0.2 / MPS_PER_PWM) and left == pytest.approx(r)
    r, left = wheel_pwm(0.5, 1.0, 100)
    assert max(abs(r), abs(left)) == pytest.approx(100)
    r0, l0 = wheel_pwm(0.5, 1.0, 10_000)
    assert r / left == pytest.approx(r0 / l0)


def test_driver_projects_plans_follows_and_a_lean_cancels() -> None:
    d = waypoint_driver(CameraModel())
    d.observe_map(room())
    d.observe_pose(0.0, 0.8, 1.0, 0.0)  # facing +x
    assert d.set_waypoint(0.0, 0.5, 0.8)
    ev, st = d.drain()
    assert [e.kind for e in ev] == [EventKind.WAYPOINT_MODE, EventKind.WAYPOINT_SET]
    assert st[-1]["state"] == "following" and len(st[-1]["path"]) == 2
    goal = d.goal
    assert goal is not None and goal[0] > 1.0 and abs(goal[1] - 1.0) < 0.02
    v, w = d.step(0.02) or (0.0, 0.0)
    assert v > 0
    assert not d.lean(1.0, 0.0, 0.8) and not d.lean(1.9, 0.0, 0.8)  # settling: the mode was just chosen
    assert not d.lean(2.1, 0.0, 0.5)  # a short lean (a tremor) does not cancel
    assert not d.lean(2.12, 0.0, 0.0)
    assert not d.lean(2.2, -0.3, 0.0)
    assert not d.lean(2.3, 0.05, 0.05)  # at the dead zone's edge: not a deliberate lean
    assert not d.lean(2.32, -0.3, 0.0)
    assert d.lean(2.48, 0.0, -0.2)  # held past cancel_lean_s
    assert d.mode == "lean" and not d.active and d.step(2.5) is None
    kinds = [e.kind for e in d.drain()[0]]
    assert kinds == [EventKind.WAYPOINT_CANCELLED, EventKind.WAYPOINT_MODE]


def test_driver_says_no_path_above_the_horizon_and_without_a_pose() -> None:
    d = waypoint_driver(CameraModel(CameraModelConfig(tilt_down_deg=10.0)))
    d.observe_map(room())
    assert not d.set_waypoint(0.0, 0.5, 0.5)
    assert "SLAM pose" in d.drain()[0][-1].detail
    d.observe_pose(0.0, 0.8, 1.0, 0.0)
    assert not d.set_waypoint(0.1, 0.5, 0.01)
    ev = d.drain()[0][-1]
    assert ev.kind == EventKind.WAYPOINT_NO_PATH and "horizon" in ev.detail
    assert d.counts["no_path"] == 2
