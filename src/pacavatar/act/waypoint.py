"""Gaze waypoints (pure): plan a path over the perceptual GNG and the free space, and follow it.

The second drive mode of issue 11 (waypoints suit gaze telepresence best, Araujo et al. 2020): a
dwell on the floor in the camera view is projected through the camera model onto the floor
(``perceive/attention.display_to_floor``) and with the robot's pose into the map; the robot then
drives there by itself. This module imports no percept (``act`` and ``perceive`` are independent):
the operator node (``nodes/operator.py``) hands it the projection and the grid's clearance
(``perceive/freespace.clearance_map``) as functions.

**Planner** (:func:`plan_path`). The perceptual GNG (``learn/platform.py``: its nodes spread over
the map's free space, its edges join neighbouring places) is the roadmap of a probabilistic
roadmap planner (Kavraki et al. 1996). Every straight segment the robot would drive is checked on
the occupancy grid: each point of it, sampled every half cell, must keep the robot's radius plus a
margin from every occupied or unknown cell (the clearance map the caller computes). Steps:

1. the goal must be in the free space with that clearance (else: no path, and why);
2. the straight segment start -> goal, when free, is the path (``via="direct"``);
3. otherwise start and goal are joined to their ``connect_k`` nearest GNG nodes within
   ``connect_radius_m`` by free segments, the GNG edges whose segments are free are kept, and A*
   (Euclidean cost and heuristic) searches that graph (``via="gng"``); the path found is shortened
   by skipping nodes wherever a straight free segment allows;
4. no path otherwise, with the reason.

The start may lie nearer an obstacle than the clearance (the robot stopped close to a wall): along
the first ``clearance`` metres of a segment from the start, the points need only the start's own
clearance.

**Follower** (:class:`PathFollower`): pure pursuit (Coulter 1992) on the path, turning on the spot
when the heading error is large, slowing near the goal, within the drive limits; done within
``goal_tolerance_m`` of the goal. :func:`wheel_pwm` turns ``(v, w)`` into the Create 2's Drive PWM
with the drive's speed limit, keeping the curvature.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar.msgs import Event, EventKind, OccupancyGrid

__all__ = [
    "MPS_PER_PWM",
    "MODES",
    "FollowCommand",
    "PathFollower",
    "Plan",
    "Roadmap",
    "WaypointConfig",
    "WaypointDriver",
    "plan_path",
    "wheel_pwm",
]

MPS_PER_PWM = 0.5 / 255.0
"""Create 2 wheel speed per Drive PWM count (255 PWM is about 0.5 m/s, as ``nodes/assembly.py``)."""


@dataclass(frozen=True, slots=True)
class WaypointConfig:
    """The waypoint mode. Defaults: the Create 2 in an indoor room, slower than leaning allows."""

    wheel_base_m: float = 0.235  # Create 2 (spec p. 27), to turn (v, w) into wheel speeds
    connect_radius_m: float = 2.0  # start and goal join GNG nodes within this distance
    connect_k: int = 8  # ... the nearest this many of them
    max_range_m: float = 3.0  # a target farther from the robot is refused (near the horizon a pixel spans metres)
    max_speed_mps: float = 0.2
    min_speed_mps: float = 0.06  # when moving: below this the motors' dead band holds the wheels
    max_turn_radps: float = 0.8
    lookahead_m: float = 0.35
    goal_tolerance_m: float = 0.08
    slow_radius_m: float = 0.5  # the speed falls linearly to min_speed within this distance of the goal
    turn_in_place_rad: float = 0.9  # a heading error above this turns on the spot
    cancel_lean: float = 0.1  # a lean this far past the dead zone (normalised) is deliberate: it cancels ...
    cancel_lean_s: float = 0.15  # ... when held this long (a tremor or settling at the dead zone's edge does not)
    settle_s: float = 2.0  # after switching to the waypoint mode leans are ignored this long: back to neutral
    pose_stale_s: float = 0.5  # no pose for this long: stand still
    stuck_s: float = 8.0  # no progress along the path for this long (the assistance holds it): give up

    def __post_init__(self) -> None:
        for name in ("connect_radius_m", "max_range_m", "max_speed_mps", "max_turn_radps", "lookahead_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"WaypointConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.min_speed_mps <= self.max_speed_mps:
            raise ValueError(f"WaypointConfig.min_speed_mps must be in 0..max_speed_mps, got {self.min_speed_mps}")
        if self.connect_k < 1:
            raise ValueError(f"WaypointConfig.connect_k must be >= 1, got {self.connect_k}")
        if not self.goal_tolerance_m > 0:
            raise ValueError(f"WaypointConfig.goal_tolerance_m must be > 0, got {self.goal_tolerance_m}")


@dataclass(frozen=True)
class Plan:
    """A planned path: ``path`` (k, 2) map metres from the start to the goal (empty when
    ``ok`` is False, and ``reason`` says why); ``via`` is ``direct`` or ``gng``."""

    ok: bool
    path: np.ndarray
    via: str = ""
    reason: str = ""

    @property
    def length_m(self) -> float:
        p = self.path
        return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) >= 2 else 0.0


def _no(reason: str) -> Plan:
    return Plan(False, np.zeros((0, 2)), "", reason)


class Roadmap:
    """The occupancy grid's clearance and the GNG, ready for :func:`plan_path` (build once per
    map). ``clearance`` (h, w) metres as ``grid.data``: from each cell to the nearest occupied or
    unknown one (0 on those; ``perceive/freespace.clearance_map``); ``need_m``: what every point
    of a path must keep (the footprint's radius and a margin, ``FreeSpaceConfig.clearance_m``)."""

    def __init__(
        self,
        grid: OccupancyGrid,
        clearance: np.ndarray,
        need_m: float,
        nodes: np.ndarray | None = None,
        edges: np.ndarray | None = None,
        config: WaypointConfig | None = None,
    ) -> None:
        self.config = config or WaypointConfig()
        self.grid = grid
        self.clearance = np.asarray(clearance, dtype=np.float64)
        if self.clearance.shape != grid.shape:
            raise ValueError(f"clearance {self.clearance.shape} does not match the grid {grid.shape}")
        self.need_m = float(need_m)
        self.nodes = np.zeros((0, 2)) if nodes is None else np.asarray(nodes, dtype=np.float64).reshape(-1, 2)
        self.edges = np.zeros((0, 2), np.int64) if edges is None else np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self._free_edges: list[tuple[int, int, float]] | None = None

    def clearance_at(self, xy: np.ndarray) -> float:
        """Clearance (m) at a map point; 0 off the grid."""
        ix, iy = self.grid.world_to_cell(np.asarray(xy, dtype=np.float64).reshape(1, 2))[0]
        h, w = self.clearance.shape
        return float(self.clearance[iy, ix]) if 0 <= ix < w and 0 <= iy < h else 0.0

    def segment_free(self, a: np.ndarray, b: np.ndarray, start_relax: bool = False) -> bool:
        """Every point of segment a-b (every half cell) keeps the clearance; with ``start_relax``
        the points within the clearance of ``a`` need only ``a``'s own clearance."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        length = float(np.hypot(*(b - a)))
        n = max(2, int(math.ceil(length / (0.5 * self.grid.resolution_m))) + 1)
        s = np.linspace(0.0, 1.0, n)
        pts = a + s[:, None] * (b - a)
        cells = self.grid.world_to_cell(pts)
        h, w = self.clearance.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        if not inside.all():
            return False
        c = self.clearance[cells[:, 1], cells[:, 0]]
        if not start_relax:
            return bool((c > self.need_m).all())
        if c[0] <= 0.0:
            return False  # the start itself is in an obstacle or the unknown
        near = s * length < self.need_m
        return bool(np.where(near, c >= min(self.need_m, float(c[0])), c > self.need_m).all())

    def free_edges(self) -> list[tuple[int, int, float]]:
        """The GNG edges whose segments are free, with their lengths (computed once)."""
        if self._free_edges is None:
            out = []
            for i, j in self.edges:
                n = len(self.nodes)
                if 0 <= i < n and 0 <= j < n and self.segment_free(self.nodes[i], self.nodes[j]):
                    out.append((int(i), int(j), float(np.hypot(*(self.nodes[j] - self.nodes[i])))))
            self._free_edges = out
        return self._free_edges


def plan_path(roadmap: Roadmap, start_xy: np.ndarray, goal_xy: np.ndarray) -> Plan:
    """A collision-free path from ``start_xy`` to ``goal_xy`` (map metres), see the module text."""
    cfg = roadmap.config
    start = np.asarray(start_xy, dtype=np.float64).reshape(2)
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    if not (np.isfinite(start).all() and np.isfinite(goal).all()):
        return _no("the start or the target is not a finite point")
    if roadmap.clearance_at(goal) <= roadmap.need_m:
        return _no("the target is not in the known free space (an obstacle, a wall or unexplored floor is too near)")
    if roadmap.clearance_at(start) <= 0.0:
        return _no("the robot's own place is not known free on the map")
    if roadmap.segment_free(start, goal, start_relax=True):
        return Plan(True, np.stack([start, goal]), "direct")
    nodes = roadmap.nodes
    n = len(nodes)
    if n == 0:
        return _no("the straight way is blocked and the perceptual GNG has no nodes yet")
    adj: dict[int, list[tuple[int, float]]] = {}

    def link(i: int, j: int, d: float) -> None:
        adj.setdefault(i, []).append((j, d))
        adj.setdefault(j, []).append((i, d))

    for i, j, d in roadmap.free_edges():
        link(i, j, d)
    s_id, g_id = n, n + 1
    for end_id, end, relax in ((s_id, start, True), (g_id, goal, False)):
        d = np.hypot(*(nodes - end).T)
        order = np.argsort(d, kind="stable")
        joined = 0
        for k in order:
            if d[k] > cfg.connect_radius_m or joined >= cfg.connect_k:
                break
            a, b = (end, nodes[k]) if relax else (nodes[k], end)
            if roadmap.segment_free(a, b, start_relax=relax):
                link(end_id, int(k), float(d[k]))
                joined += 1
        if joined == 0:
            what = "the robot" if relax else "the target"
            r = cfg.connect_radius_m
            return _no(f"no perceptual GNG node within {r:g} m is reachable from {what} in a free line")
    pts = np.vstack([nodes, start, goal])
    route = _astar(adj, pts, s_id, g_id)
    if route is None:
        return _no("the perceptual GNG's free edges do not join the robot's place to the target")
    return Plan(True, _shortcut(roadmap, pts[route]), "gng")


def _astar(adj: dict[int, list[tuple[int, float]]], pts: np.ndarray, s: int, g: int) -> list[int] | None:
    def h(i: int) -> float:
        return float(math.hypot(*(pts[g] - pts[i])))

    best = {s: 0.0}
    came: dict[int, int] = {}
    heap = [(h(s), 0.0, s)]
    done: set[int] = set()
    while heap:
        _f, cost, i = heapq.heappop(heap)
        if i == g:
            route = [g]
            while route[-1] != s:
                route.append(came[route[-1]])
            return route[::-1]
        if i in done:
            continue
        done.add(i)
        for j, d in adj.get(i, ()):
            c = cost + d
            if c < best.get(j, math.inf):
                best[j] = c
                came[j] = i
                heapq.heappush(heap, (c + h(j), c, j))
    return None


def _shortcut(roadmap: Roadmap, path: np.ndarray) -> np.ndarray:
    """Drop intermediate points wherever the straight segment past them is free (greedy)."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not roadmap.segment_free(path[i], path[j], start_relax=(i == 0)):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


@dataclass(frozen=True, slots=True)
class FollowCommand:
    v_mps: float
    w_radps: float
    done: bool
    remaining_m: float


class PathFollower:
    """Pure pursuit along a path; ``step(pose)`` -> :class:`FollowCommand` (``done`` within the
    goal tolerance, then 0, 0). Progress along the path only moves forward."""

    def __init__(self, path: np.ndarray, config: WaypointConfig | None = None) -> None:
        self.config = config or WaypointConfig()
        p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        if len(p) < 1:
            raise ValueError("a path needs at least one point")
        self.path = p if len(p) >= 2 else np.vstack([p, p])
        seg = np.diff(self.path, axis=0)
        self._len = np.hypot(*seg.T)
        self._cum = np.concatenate([[0.0], np.cumsum(self._len)])
        self._s = 0.0  # progress: arc length of the projection of the robot onto the path

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the nearest point of the path not behind the current progress."""
        best_d, best_s = math.inf, self._s
        for k in range(len(self._len)):
            if self._cum[k + 1] < self._s - 1e-9:
                continue
            a, L = self.path[k], self._len[k]
            u = 0.0 if L <= 0 else float(np.clip(np.dot(xy - a, self.path[k + 1] - a) / (L * L), 0.0, 1.0))
            s = max(self._s, self._cum[k] + u * L)
            q = self._point(s)
            d = float(np.hypot(*(xy - q)))
            if d < best_d - 1e-12:
                best_d, best_s = d, s
        return best_s

    def _point(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self._cum[-1])
        k = min(int(np.searchsorted(self._cum, s, side="right")) - 1, len(self._len) - 1)
        L = self._len[k]
        u = 0.0 if L <= 0 else (s - self._cum[k]) / L
        return np.asarray(self.path[k] + u * (self.path[k + 1] - self.path[k]))

    def step(self, x_m: float, y_m: float, theta_rad: float) -> FollowCommand:
        cfg = self.config
        xy = np.array([x_m, y_m])
        goal = self.path[-1]
        to_goal = float(np.hypot(*(goal - xy)))
        self._s = self._project(xy)
        remaining = (self._cum[-1] - self._s) + float(np.hypot(*(self._point(self._s) - xy)))
        if to_goal <= cfg.goal_tolerance_m:
            return FollowCommand(0.0, 0.0, True, to_goal)
        target = self._point(self._s + cfg.lookahead_m)
        if float(np.hypot(*(target - xy))) < 1e-6:
            target = goal
        dx, dy = target - xy
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        fx, fy = c * dx + s * dy, -s * dx + c * dy  # the target in the robot frame
        alpha = math.atan2(fy, fx)
        if abs(alpha) > cfg.turn_in_place_rad:
            return FollowCommand(0.0, math.copysign(cfg.max_turn_radps, alpha), False, remaining)
        ld = max(1e-6, math.hypot(fx, fy))
        k = 2.0 * math.sin(alpha) / ld  # curvature of the arc through the target
        v = cfg.max_speed_mps * min(1.0, to_goal / cfg.slow_radius_m)
        v = max(cfg.min_speed_mps, v)
        w = k * v
        if abs(w) > cfg.max_turn_radps:  # keep the arc, slow down along it
            v *= cfg.max_turn_radps / abs(w)
            w = math.copysign(cfg.max_turn_radps, w)
        return FollowCommand(v, w, False, remaining)


def wheel_pwm(v_mps: float, w_radps: float, max_pwm: int, wheel_base_m: float = 0.235) -> tuple[float, float]:
    """(right, left) Drive PWM for speed ``v`` and turn rate ``w`` (differential drive), scaled
    down together so neither exceeds ``max_pwm`` (the same arc, slower)."""
    half = 0.5 * wheel_base_m
    p_r = (v_mps + w_radps * half) / MPS_PER_PWM
    p_l = (v_mps - w_radps * half) / MPS_PER_PWM
    m = max(abs(p_r), abs(p_l))
    if m > max_pwm:
        p_r, p_l = p_r * max_pwm / m, p_l * max_pwm / m
    return p_r, p_l


MODES = ("lean", "waypoint")


class WaypointDriver:
    """The waypoint mode of the operator side (``nodes/operator.py``), without the bus: the map,
    the perceptual GNG and the robot's pose go in (``observe_*``); a target in normalised camera
    image coordinates (``set_waypoint``) is projected and planned; ``step`` gives the ``(v, w)``
    to drive, or None when there is nothing to follow. ``drain()`` hands out the events
    (``waypoint.*``) and the plan states (the ``operator/waypoint`` messages) since the last call.

    Frames: the goal, the path and the pose are in the SLAM map's frame (``slam/pose``); a GNG in
    another frame (``frame_id`` not ``map``) is not used as a roadmap (only the straight line).

    ``to_floor(u, v)``: the floor point ``(x_forward_m, y_left_m)`` in the robot frame shown at
    normalised image point ``(u, v)``, None off the floor; ``clearance(grid)`` and ``need_m``: as
    :class:`Roadmap` takes them.
    """

    def __init__(
        self,
        to_floor: Callable[[float, float], tuple[float, float] | None],
        clearance: Callable[[OccupancyGrid], np.ndarray],
        need_m: float,
        config: WaypointConfig | None = None,
    ) -> None:
        self.config = config or WaypointConfig()
        self.to_floor = to_floor
        self.clearance = clearance
        self.need_m = need_m
        self.mode = "lean"
        self.state = "idle"  # idle | following | reached | cancelled | no_path
        self.goal: np.ndarray | None = None
        self.plan: Plan | None = None
        self._follower: PathFollower | None = None
        self._grid: OccupancyGrid | None = None
        self._graph: tuple[str, np.ndarray, np.ndarray] | None = None
        self._roadmap: Roadmap | None = None
        self._pose: tuple[float, float, float, float] | None = None  # t, x, y, theta
        self._lean_since: float | None = None
        self._settle_until = -math.inf
        self._best_remaining = math.inf
        self._progress_t = 0.0
        self._events: list[Event] = []
        self._states: list[dict[str, Any]] = []
        self.counts = {"set": 0, "reached": 0, "cancelled": 0, "no_path": 0}

    # -- inputs ---------------------------------------------------------------------------------
    def observe_map(self, grid: OccupancyGrid) -> None:
        self._grid = grid
        self._roadmap = None  # rebuilt when next needed

    def observe_graph(self, frame_id: str, nodes: np.ndarray, edges: np.ndarray) -> None:
        self._graph = (frame_id, nodes, edges)
        self._roadmap = None

    def observe_pose(self, t_s: float, x_m: float, y_m: float, theta_rad: float) -> None:
        self._pose = (t_s, x_m, y_m, theta_rad)

    @property
    def active(self) -> bool:
        """A path is being followed."""
        return self._follower is not None

    # -- requests -------------------------------------------------------------------------------
    def set_mode(self, t_s: float, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if mode == self.mode:
            return
        if mode == "lean" and self.active:
            self.cancel(t_s, "lean mode chosen")
        self.mode = mode
        if mode == "waypoint":
            self._settle_until = t_s + self.config.settle_s  # the operator is still coming back to neutral
        self._event(t_s, EventKind.WAYPOINT_MODE, mode, {"mode": mode})
        self._publish_state(t_s, "")

    def set_waypoint(self, t_s: float, u: float, v: float) -> bool:
        """A target at normalised image point ``(u, v)``; True if a path was planned (and the
        mode is ``waypoint`` from now on)."""
        if self.active:
            self.cancel(t_s, "a new target was chosen")
        if self.mode != "waypoint":
            self.set_mode(t_s, "waypoint")
        why = self._why_not(t_s, u, v)
        floor = None if why is not None else self.to_floor(u, v)
        if floor is None:
            return self._no_path(t_s, why or "the point is at or above the horizon, not on the floor", None)
        assert self._pose is not None and self._grid is not None
        _t, x, y, th = self._pose
        xf, yl = floor
        c, sn = math.cos(th), math.sin(th)
        goal = np.array([x + c * xf - sn * yl, y + sn * xf + c * yl])  # the robot frame into the map
        if math.hypot(xf, yl) > self.config.max_range_m:
            return self._no_path(t_s, f"the target is {math.hypot(xf, yl):.1f} m away, beyond "
                                      f"{self.config.max_range_m:g} m", goal)  # fmt: skip
        plan = plan_path(self._roadmap_now(), np.array([x, y]), goal)
        if not plan.ok:
            return self._no_path(t_s, plan.reason, goal)
        self.goal, self.plan = goal, plan
        self._follower = PathFollower(plan.path, self.config)
        self.state = "following"
        self._best_remaining, self._progress_t = math.inf, t_s
        self.counts["set"] += 1
        self._event(t_s, EventKind.WAYPOINT_SET, f"{plan.length_m:.2f} m via {plan.via}", self._plan_data())
        self._publish_state(t_s, "")
        return True

    def _why_not(self, t_s: float, u: float, v: float) -> str | None:
        if not (math.isfinite(u) and math.isfinite(v) and 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
            return f"({u:g}, {v:g}) is not in the camera image"
        if self._pose is None or t_s - self._pose[0] > self.config.pose_stale_s:
            return "the robot's place on the map is not known (no recent SLAM pose)"
        if self._grid is None:
            return "there is no map yet"
        return None

    def cancel(self, t_s: float, why: str) -> None:
        """Stop following (a lean, STOP, a new target); the mode stays as it is."""
        if not self.active:
            return
        self._follower = None
        self.state = "cancelled"
        self.counts["cancelled"] += 1
        self._event(t_s, EventKind.WAYPOINT_CANCELLED, why, self._plan_data())
        self._publish_state(t_s, why)

    def lean(self, t_s: float, nx: float, ny: float) -> bool:
        """The operator's lean this tick (normalised, after the dead zone); True when a lean of
        at least ``cancel_lean`` held for ``cancel_lean_s`` cancels the waypoint mode (the caller
        drives by the lean again). For ``settle_s`` after the switch to the waypoint mode leans do
        not count: whoever chose it by gaze may still be leaning (STOP always counts)."""
        if self.mode != "waypoint":
            return False
        if t_s < self._settle_until or math.hypot(nx, ny) < self.config.cancel_lean:
            self._lean_since = None
            return False
        if self._lean_since is None:
            self._lean_since = t_s
        if t_s - self._lean_since + 1e-9 < self.config.cancel_lean_s:
            return False
        self._lean_since = None
        self.cancel(t_s, "the operator leaned")
        self.set_mode(t_s, "lean")
        return True

    # -- driving --------------------------------------------------------------------------------
    def step(self, t_s: float) -> tuple[float, float] | None:
        """``(v_mps, w_radps)`` along the path, ``(0, 0)`` with no fresh pose, None when not following."""
        f = self._follower
        if f is None:
            return None
        if self._pose is None or t_s - self._pose[0] > self.config.pose_stale_s:
            return 0.0, 0.0
        _t, x, y, th = self._pose
        cmd = f.step(x, y, th)
        if cmd.done:
            self._follower = None
            self.state = "reached"
            self.counts["reached"] += 1
            self._event(t_s, EventKind.WAYPOINT_REACHED, f"{cmd.remaining_m * 100:.0f} cm from the target",
                        {**self._plan_data(), "error_m": cmd.remaining_m})  # fmt: skip
            self._publish_state(t_s, "")
            return 0.0, 0.0
        if cmd.remaining_m < self._best_remaining - 0.05:
            self._best_remaining, self._progress_t = cmd.remaining_m, t_s
        elif t_s - self._progress_t > self.config.stuck_s:
            self._follower = None
            self._no_path(t_s, f"no progress for {self.config.stuck_s:g} s (blocked)", self.goal)
            return 0.0, 0.0
        return cmd.v_mps, cmd.w_radps

    # -- outputs --------------------------------------------------------------------------------
    def drain(self) -> tuple[list[Event], list[dict[str, Any]]]:
        ev, st = self._events, self._states
        self._events, self._states = [], []
        return ev, st

    def _roadmap_now(self) -> Roadmap:
        if self._roadmap is None:
            assert self._grid is not None
            g = self._graph
            nodes, edges = (g[1], g[2]) if g is not None and g[0] == "map" else (None, None)
            self._roadmap = Roadmap(self._grid, self.clearance(self._grid), self.need_m, nodes, edges, self.config)
        return self._roadmap

    def _no_path(self, t_s: float, why: str, goal: np.ndarray | None) -> bool:
        self.state = "no_path"
        self.goal, self.plan = goal, None
        self.counts["no_path"] += 1
        data: dict[str, Any] = {"goal": None if goal is None else [float(goal[0]), float(goal[1])]}
        self._event(t_s, EventKind.WAYPOINT_NO_PATH, why, data)
        self._publish_state(t_s, why)
        return False

    def _plan_data(self) -> dict[str, Any]:
        p = self.plan
        return {
            "goal": None if self.goal is None else [float(self.goal[0]), float(self.goal[1])],
            "via": "" if p is None else p.via,
            "length_m": None if p is None else p.length_m,
        }

    def _event(self, t_s: float, kind: str, detail: str, data: dict[str, Any]) -> None:
        self._events.append(Event(t_s=t_s, kind=kind, detail=detail, source="operator", data=data))

    def _publish_state(self, t_s: float, detail: str) -> None:
        p = self.plan if self.state == "following" else None
        self._states.append(
            {
                "t_s": t_s,
                "mode": self.mode,
                "state": self.state,
                "goal": None if self.goal is None else [float(self.goal[0]), float(self.goal[1])],
                "path": [] if p is None else [[float(a), float(b)] for a, b in p.path],
                "via": "" if p is None else p.via,
                "length_m": None if p is None else p.length_m,
                "detail": detail,
            }
        )
