"""The simulated world, Gymnasium-shaped: ``reset(seed)``, ``step(dt_s)``, seeded and deterministic.

    >>> from pacavatar.world.scenario import load_scenario
    >>> from pacavatar.world.world import World
    >>> world = World(load_scenario(None), seed=1)
    >>> world.body.drive_pwm(120, 120)      # right, left (Create 2 Drive PWM)
    >>> world.step(1.0)                      # 200 physics steps
    >>> round(world.pose().x_m, 1) > 2.0
    True

One seed drives three independent ``numpy.random.Generator`` streams (spawned from one
``SeedSequence``): the robot's encoder slip, the lidar's noise and the camera's sensor noise, so
rendering a frame more or less often does not change the robot's path. All three are noise of the
moment: ``World(scenario, seed=s, repeat=k)`` with ``k > 0`` (another session in the same world) spawns
them from ``world/seeds.py``'s ``repeat_sequence(s, k)`` instead, and the course, which comes from the scenario
alone, stays the same; ``repeat = 0`` is what the seed always gave.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacavatar.msgs import Event, Pose2D
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.world.camera import CameraRenderer
from pacavatar.world.geometry import Line, min_distance_to_map
from pacavatar.world.lidar import WorldLidar
from pacavatar.world.robot import (
    BEARING,
    CLIFF_BITS,
    DROP_BITS,
    FLAG_CLIFF,
    FLAG_COLLISION,
    FLAG_WHEEL_DROP,
    Create2Robot,
    RobotConfig,
)
from pacavatar.world.scenario import Scenario
from pacavatar.world.seeds import check_repeat, repeat_sequence

__all__ = ["World", "WorldConfig"]

_CLIFF_NAMES = ("left", "front_left", "front_right", "right")


@dataclass(frozen=True)
class WorldConfig(RobotConfig):
    """How the world is simulated: the Create 2's physical model (every ``RobotConfig`` field,
    e.g. ``motor_time_constant_s``, ``encoder_slip_sigma`` (None = the scenario's)) plus the
    world's own settings below. The robot reads only its ``RobotConfig`` fields."""

    physics_rate_hz: float = 200.0
    camera_noise: bool = True


class World:
    """The simulated physical world for one scenario (see the module docstring)."""

    def __init__(self, scenario: Scenario, config: WorldConfig = WorldConfig(), seed: int = 0, repeat: int = 0) -> None:
        if not config.physics_rate_hz > 0:
            raise ValueError(f"physics_rate_hz must be > 0, got {config.physics_rate_hz}")
        self.repeat = check_repeat(repeat)
        self.scenario = scenario
        self.config = config
        self.line: Line = scenario.line
        self._h_us = int(round(1e6 / config.physics_rate_hz))
        self.body = Create2Robot(
            config,
            scenario.segments,
            scenario.circles,
            scenario.spot_array,
            scenario.robot.encoder_slip_sigma,
            scenario.robot.battery_start_voltage_v,
        )
        self.camera_model = CameraModel(scenario.camera.model_config())
        self._rngs = self._spawn(seed)
        self.lidar_body = WorldLidar(scenario, self._pose_at, self._rngs[1])
        self._renderer = CameraRenderer(scenario, self.camera_model)
        self._seed = seed
        self._alloc(16)
        self.reset(seed)

    def _spawn(self, seed: int) -> list[np.random.Generator]:
        root = repeat_sequence(seed, self.repeat) if self.repeat else np.random.SeedSequence(seed)
        return [np.random.default_rng(s) for s in root.spawn(3)]

    # --- Gymnasium-shaped lifecycle --------------------------------------------------------

    def reset(self, seed: int | None = None) -> Pose2D:
        """Back to the scenario's start pose at t = 0 (robot at rest, encoders 0, battery at the
        start voltage). A ``seed`` reseeds every noise stream; ``None`` continues them."""
        if seed is not None:
            self._seed = seed
            self._rngs = self._spawn(seed)
            self.lidar_body.rng = self._rngs[1]
        self._t_us = 0
        x, y, th = self.scenario.start_xy_theta
        self.body.reset(x, y, th)
        self._prev = (0.0, x, y, th)
        self._cur = (0.0, x, y, th)
        self._events: list[Event] = []
        return self.pose()

    def step(self, dt_s: float) -> None:
        """Advance time by ``dt_s`` seconds: whole physics steps of 1/physics_rate_hz and, if
        ``dt_s`` is not a multiple of that, one shorter step so the physics ends exactly at
        ``t_s + dt_s`` (the integration is exact for any step length). Time is kept in whole
        microseconds (``dt_s`` is rounded to 1 us, as ``SimClock`` does), so it never drifts."""
        n_us = int(round(dt_s * 1e6))
        if n_us < 0:
            raise ValueError(f"step(dt_s) needs dt_s >= 0, got {dt_s}")
        if n_us == 0:
            return
        full, rem = divmod(n_us, self._h_us)
        n = full + (1 if rem else 0)
        if n > len(self._buf_steps):
            self._alloc(n)
        steps = self._buf_steps[:n]
        steps[:] = self._h_us * 1e-6
        if rem:
            steps[-1] = rem * 1e-6
        noise = self._buf_noise[:n]
        self._rngs[0].standard_normal(out=noise)
        poses = self._buf_pose[:n]
        flags = self._buf_flags[:n]
        any_flags = self.body.advance(steps, noise, poses, flags)
        t0_us = self._t_us
        self._t_us += n_us
        t_end = self._t_us * 1e-6
        if n >= 2:
            self._prev = (t_end - float(steps[-1]), float(poses[-2, 0]), float(poses[-2, 1]), float(poses[-2, 2]))
        else:
            self._prev = self._cur
        self._cur = (t_end, float(poses[-1, 0]), float(poses[-1, 1]), float(poses[-1, 2]))
        if any_flags:
            self._emit_events(t0_us, steps, poses, flags)

    def _alloc(self, n: int) -> None:
        """Scratch arrays for up to ``n`` physics steps per ``step()`` call."""
        self._buf_steps = np.empty(n)
        self._buf_noise = np.empty((n, 2))
        self._buf_pose = np.empty((n, 3))
        self._buf_flags = np.zeros(n, dtype=np.int64)

    def _emit_events(self, t0_us: int, steps: np.ndarray, poses: np.ndarray, flags: np.ndarray) -> None:
        t_k = t0_us * 1e-6 + np.cumsum(steps)
        s = self.body.s
        for k in np.flatnonzero(flags):
            f = int(flags[k])
            x, y, th = (float(v) for v in poses[k])
            t = float(t_k[k])
            if f & FLAG_COLLISION:
                bearing = float(s[BEARING])
                self._events.append(
                    Event(
                        t_s=t,
                        kind="world.collision",
                        source="world",
                        detail=f"collision {self.body.collisions} at ({x:.2f}, {y:.2f}), "
                        f"bearing {math.degrees(bearing):.0f} deg",
                        data={
                            "x_m": x,
                            "y_m": y,
                            "theta_rad": th,
                            "bearing_rad": bearing,
                            "count": self.body.collisions,
                        },
                    )
                )
            if f & FLAG_CLIFF:
                bits = int(s[CLIFF_BITS])
                names = [n for i, n in enumerate(_CLIFF_NAMES) if bits & (1 << i)]
                self._events.append(
                    Event(
                        t_s=t,
                        kind="world.cliff",
                        source="world",
                        detail=f"cliff under {', '.join(names) or 'sensor'} at ({x:.2f}, {y:.2f})",
                        data={"x_m": x, "y_m": y, "theta_rad": th, "sensors": names},
                    )
                )
            if f & FLAG_WHEEL_DROP:
                bits = int(s[DROP_BITS])
                wheels = [n for i, n in enumerate(("left", "right")) if bits & (1 << i)]
                self._events.append(
                    Event(
                        t_s=t,
                        kind="world.wheel_drop",
                        source="world",
                        detail=f"{' and '.join(wheels) or 'a'} wheel dropped at ({x:.2f}, {y:.2f})",
                        data={"x_m": x, "y_m": y, "theta_rad": th, "wheels": wheels},
                    )
                )

    # --- state -----------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self._t_us * 1e-6

    @property
    def seed(self) -> int:
        return self._seed

    def pose(self) -> Pose2D:
        """Ground-truth pose of the robot (world frame) now."""
        x, y, th = self.body.pose
        return Pose2D(t_s=self.t_s, x_m=x, y_m=y, theta_rad=th)

    def _pose_at(self, t_s: float) -> tuple[float, float, float]:
        """Robot pose at ``t_s``, interpolated between the last two physics steps (clamped)."""
        t0, x0, y0, th0 = self._prev
        t1, x1, y1, th1 = self._cur
        if t_s >= t1 or t1 <= t0:
            return x1, y1, th1
        if t_s <= t0:
            return x0, y0, th0
        f = (t_s - t0) / (t1 - t0)
        dth = math.remainder(th1 - th0, 2.0 * math.pi)
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0), th0 + f * dth

    @property
    def collisions(self) -> int:
        """Collisions so far (each new contact with a wall or obstacle counts once)."""
        return self.body.collisions

    def events(self) -> list[Event]:
        """Drain ``world.collision`` / ``world.cliff`` / ``world.wheel_drop`` events."""
        ev, self._events = self._events, []
        return ev

    # --- sensors ---------------------------------------------------------------------------

    def render_camera(self) -> np.ndarray:
        """The robot's first-person camera image now, (H, W, 3) uint8 RGB."""
        x, y, th = self.body.pose
        rng = self._rngs[2] if self.config.camera_noise else None
        return self._renderer.render(x, y, th, rng)

    def prepare_camera(self) -> Callable[[], np.ndarray]:
        """``render_camera`` in two steps (``CameraRenderer.prepare``): the pose and the noise are
        taken now; the returned function makes that frame later, on another thread (all its rows)."""
        x, y, th = self.body.pose
        rng = self._rngs[2] if self.config.camera_noise else None
        return self._renderer.prepare(x, y, th, rng, rows_helper=False)

    # --- maps for the cognitive platform ---------------------------------------------------

    def occupancy_grid(self, resolution_m: float = 0.05) -> tuple[np.ndarray, tuple[float, float], float]:
        """The TRUE map as ``(grid, origin_xy, resolution_m)``.

        ``grid[iy, ix]`` is 0 (free) or 100 (occupied: walls, obstacles and everything outside
        the room); cell ``[iy, ix]`` covers ``origin + ([ix, ix+1), [iy, iy+1)) * resolution``.
        """
        res = float(resolution_m)
        walls = self.scenario.walls
        x0 = float(walls[:, 0].min()) - res
        y0 = float(walls[:, 1].min()) - res
        nx = int(math.ceil((walls[:, 0].max() + res - x0) / res))
        ny = int(math.ceil((walls[:, 1].max() + res - y0) / res))
        cx = x0 + (np.arange(nx) + 0.5) * res
        cy = y0 + (np.arange(ny) + 0.5) * res
        gx, gy = np.meshgrid(cx, cy)
        xs, ys = gx.ravel(), gy.ravel()
        free = self.scenario.inside_room(xs, ys) & ~self.scenario.inside_obstacle(xs, ys)
        d = np.empty(len(xs))
        min_distance_to_map(xs, ys, self.scenario.segments, self.scenario.circles, d)
        free &= d > res * math.sqrt(0.5)  # a wall through the cell occupies it
        grid = np.where(free, 0, 100).astype(np.uint8).reshape(ny, nx)
        return grid, (x0, y0), res

    def free_points(
        self, n: int, rng: np.random.Generator, robot_radius_m: float = 0.17, margin_m: float = 0.05
    ) -> np.ndarray:
        """``(n, 2)`` points (m) uniform over the floor where a robot of ``robot_radius_m``
        fits with ``margin_m`` to spare (rejection sampling over the room's bounding box)."""
        walls = self.scenario.walls
        lo = walls.min(axis=0)
        hi = walls.max(axis=0)
        need = robot_radius_m + margin_m
        out: list[np.ndarray] = []
        got = 0
        for _ in range(1000):
            m = max(64, 2 * (n - got))
            p = lo + (hi - lo) * rng.random((m, 2))
            ok = self.scenario.inside_room(p[:, 0], p[:, 1])
            ok &= ~self.scenario.inside_obstacle(p[:, 0], p[:, 1])
            ok &= self.scenario.clearance_m(p[:, 0], p[:, 1]) >= need
            p = p[ok]
            out.append(p)
            got += len(p)
            if got >= n:
                return np.concatenate(out)[:n]
        raise ValueError(
            f"no free floor for a robot of radius {robot_radius_m} m + {margin_m} m margin in {self.scenario.name}"
        )
