"""Scenarios: the room, the red line, the scripted hazards and the sensor settings, as TOML.

``load_scenario(None)`` reads the packaged ``scenarios/default.toml`` (a course like the paper's
Figs. 8-9); ``load_scenario(path)`` reads a file; ``parse_scenario(dict, source=...)`` validates an
already-parsed table. Every problem raises ``ScenarioError`` (a ``ValueError``) whose one-line
message names the file and the field path (the tables are parsed by ``dataconf.from_dict``, the
one parser of the configuration, with the ranges in the fields), e.g.
``scenario.toml: lidar.scan_frequency_hz = 20 is out of range 5..12``.

TOML layout (all lengths in metres, angles in degrees, colours as ``[r, g, b]`` 0..255)::

    name = "default"
    description = "..."
    [room]        walls = [[x, y], ...] (closed polygon), wall_rgb, wall_height_m, floor_rgb,
                  floor_texture = "boards" | "tiles", texture_seed
    [[obstacles]] kind = "polygon", points = [[x, y], ...]  |  kind = "circle", center, radius_m;
                  name, rgb, height_m, lidar_reflectivity (0..1)
    [line]        width_m, rgb, and either points = [[x, y], ...] (closed polyline) or
                  start = [x, y, heading_deg] with segments = [{straight_m = 1.0},
                  {arc_radius_m = 1.0, arc_angle_deg = 90.0} (+ = left/CCW), ...]
    [start]       x_m, y_m, theta_deg (optional; default = where the line starts, facing along it)
    [[spots]]     kind = "cliff" | "wheel_drop", x_m, y_m, radius_m, note
    [lidar]       scan_frequency_hz, sample_rate_hz, range_min_m, range_max_m, noise_sigma_m,
                  invalid_probability, glancing_incidence_deg, dark_reflectivity,
                  dark_dropout_probability, mount_x_m, mount_y_m, mount_yaw_deg
    [camera]      width_px, height_px, hfov_deg, height_m, tilt_down_deg, forward_offset_m,
                  frame_rate_hz, noise_sigma_dn, vignetting
    [robot]       encoder_slip_sigma, battery_start_voltage_v
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pacavatar.dataconf import ConfigError, bounded, bounds, from_dict
from pacavatar.perceive.camera_model import CameraModelConfig
from pacavatar.world.geometry import Line, min_distance_to_map, points_in_polygon

__all__ = [
    "CameraSettings",
    "CircleObstacle",
    "LidarSettings",
    "PolygonObstacle",
    "RobotSettings",
    "Scenario",
    "ScenarioError",
    "Spot",
    "load_scenario",
    "parse_scenario",
    "scenario_names",
]

LINE_SPACING_M = 0.01
"""Point spacing of the dense polyline the line primitives are expanded into."""
LINE_CLOSURE_TOLERANCE_M = 0.02
LINE_CLOSURE_TOLERANCE_DEG = 2.0


class ScenarioError(ValueError):
    """A scenario file is malformed, misses a field, or has a wrong-typed / out-of-range one."""


# ---------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True)
class PolygonObstacle:
    name: str
    points: tuple[tuple[float, float], ...]
    rgb: tuple[int, int, int]
    height_m: float
    lidar_reflectivity: float


@dataclass(frozen=True)
class CircleObstacle:
    name: str
    x_m: float
    y_m: float
    radius_m: float
    rgb: tuple[int, int, int]
    height_m: float
    lidar_reflectivity: float


@dataclass(frozen=True)
class Spot:
    """A scripted hazard on the floor, a disc of ``radius_m`` at ``(x_m, y_m)``.

    ``kind = "cliff"``: the floor falls away (a step down): the cliff sensors over it trip, and a
    wheel over it drops. ``kind = "wheel_drop"``: a dip the cliff sensors do not see (e.g. a
    floor grate) where a wheel over it drops.
    """

    kind: str
    x_m: float
    y_m: float
    radius_m: float
    note: str = ""


@dataclass(frozen=True)
class LidarSettings:
    scan_frequency_hz: float = bounded(7.0, 5, 12)
    sample_rate_hz: float = bounded(9000.0, 4000, 9000)
    range_min_m: float = bounded(0.28, 0.05, 1.0)
    range_max_m: float = bounded(16.0, 1.0, 16.0)
    noise_sigma_m: float = bounded(0.01, 0.0, 0.2)
    invalid_probability: float = bounded(0.005, 0, 0.5)
    glancing_incidence_deg: float = bounded(80.0, 30, 90)
    dark_reflectivity: float = bounded(0.15, 0, 1)
    dark_dropout_probability: float = bounded(0.5, 0, 1)
    mount_x_m: float = bounded(0.0, -0.2, 0.2)
    mount_y_m: float = bounded(0.0, -0.2, 0.2)
    mount_yaw_deg: float = bounded(0.0, -180, 180)


@dataclass(frozen=True)
class CameraSettings:
    width_px: int = bounded(320, 16, 1920)
    height_px: int = bounded(240, 16, 1080)
    hfov_deg: float = bounded(70.0, 20, 120)
    height_m: float = bounded(0.30, 0.05, 2.0)
    tilt_down_deg: float = bounded(35.0, 0, 80)
    forward_offset_m: float = bounded(0.10, -0.2, 0.3)
    frame_rate_hz: float = bounded(15.0, 1, 60)
    noise_sigma_dn: float = bounded(3.0, 0, 50)
    vignetting: float = bounded(0.35, 0, 0.9)

    def model_config(self) -> CameraModelConfig:
        return CameraModelConfig(
            width_px=self.width_px,
            height_px=self.height_px,
            hfov_deg=self.hfov_deg,
            height_m=self.height_m,
            tilt_down_deg=self.tilt_down_deg,
            forward_offset_m=self.forward_offset_m,
        )


@dataclass(frozen=True)
class RobotSettings:
    encoder_slip_sigma: float = bounded(0.01, 0, 0.2)
    battery_start_voltage_v: float = bounded(16.0, 12.0, 17.0)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. ``segments``/``circles`` are the map arrays of ``geometry``; the
    per-primitive ``materials`` index into ``material_rgb`` / ``material_height_m`` /
    ``material_reflectivity`` (material 0 is the room's walls)."""

    name: str
    description: str
    source: str
    walls: np.ndarray  # (n, 2) float64, closed polygon
    wall_rgb: tuple[int, int, int]
    wall_height_m: float
    floor_rgb: tuple[int, int, int]
    floor_texture: str
    texture_seed: int
    obstacles: tuple[PolygonObstacle | CircleObstacle, ...]
    line: Line
    line_rgb: tuple[int, int, int]
    start_xy_theta: tuple[float, float, float]  # metres, metres, radians
    spots: tuple[Spot, ...]
    lidar: LidarSettings
    camera: CameraSettings
    robot: RobotSettings
    segments: np.ndarray = field(repr=False)  # (ns, 4)
    circles: np.ndarray = field(repr=False)  # (nc, 3)
    materials: np.ndarray = field(repr=False)  # (ns + nc,) int64
    material_rgb: np.ndarray = field(repr=False)  # (k, 3) float64 0..255
    material_height_m: np.ndarray = field(repr=False)  # (k,)
    material_reflectivity: np.ndarray = field(repr=False)  # (k,)

    @property
    def line_width_m(self) -> float:
        return self.line.width_m

    @property
    def spot_array(self) -> np.ndarray:
        """(k, 4) float64 rows ``x, y, radius, kind`` (kind 0 = cliff, 1 = wheel_drop)."""
        if not self.spots:
            return np.zeros((0, 4))
        return np.array([[s.x_m, s.y_m, s.radius_m, 0.0 if s.kind == "cliff" else 1.0] for s in self.spots])

    def clearance_m(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Distance (m) from each point to the nearest wall or obstacle surface."""
        xs = np.ascontiguousarray(xs, dtype=np.float64)
        ys = np.ascontiguousarray(ys, dtype=np.float64)
        out = np.empty(len(xs))
        min_distance_to_map(xs, ys, self.segments, self.circles, out)
        return out

    def inside_room(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        out = np.empty(len(xs), dtype=np.bool_)
        points_in_polygon(
            np.ascontiguousarray(xs, dtype=np.float64), np.ascontiguousarray(ys, dtype=np.float64), self.walls, out
        )
        return out

    def inside_obstacle(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        xs = np.ascontiguousarray(xs, dtype=np.float64)
        ys = np.ascontiguousarray(ys, dtype=np.float64)
        occ = np.zeros(len(xs), dtype=np.bool_)
        tmp = np.empty(len(xs), dtype=np.bool_)
        for ob in self.obstacles:
            if isinstance(ob, PolygonObstacle):
                points_in_polygon(xs, ys, np.array(ob.points, dtype=np.float64), tmp)
                occ |= tmp
            else:
                occ |= np.hypot(xs - ob.x_m, ys - ob.y_m) <= ob.radius_m
        return occ


# ---------------------------------------------------------------------------------------------
# the file's tables, parsed by ``dataconf.from_dict`` (types and ranges in the fields)

RGB = tuple[int, int, int]
XY = tuple[float, float]


def _rgb(default: RGB) -> Any:
    return field(default=default, metadata=bounds(0, 255))


@dataclass(frozen=True)
class _Room:
    walls: tuple[XY, ...] = field(metadata=bounds(min_len=3))
    wall_rgb: RGB = _rgb((205, 200, 190))
    wall_height_m: float = bounded(2.5, 0.1, 10.0)
    floor_rgb: RGB = _rgb((170, 130, 90))
    floor_texture: Literal["boards", "tiles", "plain"] = "boards"
    texture_seed: int = bounded(0, 0, 2**31 - 1)


@dataclass(frozen=True)
class _Obstacle:
    kind: Literal["polygon", "circle"]
    name: str = ""
    rgb: RGB = _rgb((120, 90, 60))
    height_m: float = bounded(0.75, 0.01, 10.0)
    lidar_reflectivity: float = bounded(0.6, 0.0, 1.0)
    points: tuple[XY, ...] | None = field(default=None, metadata=bounds(min_len=3))  # a polygon
    center: XY | None = None  # a circle
    radius_m: float | None = bounded(None, 0.01, 10.0)


@dataclass(frozen=True)
class _Segment:
    straight_m: float | None = bounded(None, 0.001, 100.0)
    arc_radius_m: float | None = bounded(None, 0.1, 100.0)
    arc_angle_deg: float | None = bounded(None, -360.0, 360.0)


@dataclass(frozen=True)
class _Line:
    width_m: float = bounded(0.05, 0.01, 0.3)
    rgb: RGB = _rgb((200, 30, 35))
    points: tuple[XY, ...] | None = field(default=None, metadata=bounds(min_len=3))
    start: tuple[float, float, float] | None = None  # x_m, y_m, heading_deg
    segments: tuple[_Segment, ...] | None = None


@dataclass(frozen=True)
class _Start:
    x_m: float
    y_m: float
    theta_deg: float


@dataclass(frozen=True)
class _Spot:
    kind: Literal["cliff", "wheel_drop"]
    x_m: float
    y_m: float
    radius_m: float = field(metadata=bounds(0.02, 2.0))
    note: str = ""


@dataclass(frozen=True)
class _ScenarioFile:
    name: str
    room: _Room
    line: _Line
    description: str = ""
    obstacles: tuple[_Obstacle, ...] = ()
    start: _Start | None = None
    spots: tuple[_Spot, ...] = ()
    lidar: LidarSettings = field(default_factory=LidarSettings)
    camera: CameraSettings = field(default_factory=CameraSettings)
    robot: RobotSettings = field(default_factory=RobotSettings)


# ---------------------------------------------------------------------------------------------
# the line


def _expand_primitives(
    start: tuple[float, float, float], segments: tuple[_Segment, ...], bad: Callable[[str], ScenarioError]
) -> tuple[np.ndarray, np.ndarray]:
    """Expand straight runs and arcs from ``start = (x, y, heading_rad)`` into a dense polyline
    (spacing <= LINE_SPACING_M) and the exact curvature (1/m, + = left) at each point.

    A straight of length L moves along the heading; an arc of radius R and signed angle a turns
    about the centre R to the left (a > 0) or right (a < 0): heading(s) = h0 + s * sign(a) / R.
    """
    x, y, h = start
    pts = [(x, y)]
    curv: list[float] = []
    for k, prim in enumerate(segments):
        where = f"line.segments[{k}]"
        if (prim.straight_m is None) == (prim.arc_radius_m is None):
            raise bad(f"{where} must have straight_m or arc_radius_m (one of them)")
        if prim.straight_m is not None:
            if prim.arc_angle_deg is not None:
                raise bad(f"unknown field {where}.arc_angle_deg (a straight run)")
            length = prim.straight_m
            n = max(1, math.ceil(length / LINE_SPACING_M))
            for i in range(1, n + 1):
                s = length * i / n
                pts.append((x + s * math.cos(h), y + s * math.sin(h)))
                curv.append(0.0)
            x, y = pts[-1]
        else:
            r = prim.arc_radius_m
            assert r is not None
            if prim.arc_angle_deg is None:
                raise bad(f"{where}.arc_angle_deg is missing")
            a = math.radians(prim.arc_angle_deg)
            if a == 0.0:
                raise bad(f"{where}.arc_angle_deg must not be 0")
            sgn = 1.0 if a > 0 else -1.0
            cx = x - sgn * r * math.sin(h)
            cy = y + sgn * r * math.cos(h)
            n = max(2, math.ceil(abs(a) * r / LINE_SPACING_M))
            for i in range(1, n + 1):
                hi_ = h + a * i / n
                pts.append((cx + sgn * r * math.sin(hi_), cy - sgn * r * math.cos(hi_)))
                curv.append(sgn / r)
            x, y = pts[-1]
            h = h + a
    # closure: back at the start, facing the start heading
    gap = math.hypot(x - start[0], y - start[1])
    dh = math.degrees(abs(math.remainder(h - start[2], 2 * math.pi)))
    if gap > LINE_CLOSURE_TOLERANCE_M or dh > LINE_CLOSURE_TOLERANCE_DEG:
        raise bad(
            f"line.segments do not close: they end at ({x:.3f}, {y:.3f}) heading "
            f"{math.degrees(h):.1f} deg, {gap:.3f} m and {dh:.1f} deg from the start"
        )
    arr = np.array(pts[:-1], dtype=np.float64)  # the last point is the first again
    # curvature at point i is that of the segment arriving at it (point 0: the last one)
    k_arr = np.array(curv, dtype=np.float64)
    k_arr = np.roll(k_arr, 1)
    return arr, k_arr


def _build_line(spec: _Line, bad: Callable[[str], ScenarioError]) -> tuple[Line, tuple[float, float, float]]:
    if (spec.points is None) == (spec.segments is None):
        raise bad("line needs exactly one of points or segments")
    if spec.points is not None:
        if spec.start is not None:
            raise bad("unknown field line.start (a line of points starts at its first point)")
        pts = np.array(spec.points, dtype=np.float64)
        d = np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)
        if np.any(d <= 1e-9):
            raise bad("line.points has repeated consecutive points")
        # resample to the dense spacing so projections and curvature are smooth enough
        dense = []
        for i in range(len(pts)):
            j = (i + 1) % len(pts)
            n = max(1, math.ceil(d[i] / LINE_SPACING_M))
            for k in range(n):
                dense.append(pts[i] + (pts[j] - pts[i]) * k / n)
        h0 = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0])
        return Line(np.array(dense), width_m=spec.width_m), (float(pts[0, 0]), float(pts[0, 1]), h0)
    assert spec.segments is not None
    if spec.start is None:
        raise bad("line.start is missing: segments start at [x_m, y_m, heading_deg]")
    if not spec.segments:
        raise bad("line.segments must be a non-empty list of tables")
    start = (spec.start[0], spec.start[1], math.radians(spec.start[2]))
    arr, curv = _expand_primitives(start, spec.segments, bad)
    return Line(arr, width_m=spec.width_m, curvature_1pm=curv), start


def _build_obstacle(k: int, o: _Obstacle, bad: Callable[[str], ScenarioError]) -> PolygonObstacle | CircleObstacle:
    where = f"obstacles[{k}]"
    name = o.name or f"{o.kind}{k}"
    if o.kind == "polygon":
        if o.points is None:
            raise bad(f"{where}.points is missing")
        if o.center is not None or o.radius_m is not None:
            raise bad(f"unknown field {where}.{'center' if o.center is not None else 'radius_m'} (a polygon)")
        return PolygonObstacle(name, o.points, o.rgb, o.height_m, o.lidar_reflectivity)
    if o.points is not None:
        raise bad(f"unknown field {where}.points (a circle)")
    if o.center is None:
        raise bad(f"{where}.center is missing")
    if o.radius_m is None:
        raise bad(f"{where}.radius_m is missing")
    return CircleObstacle(name, o.center[0], o.center[1], o.radius_m, o.rgb, o.height_m, o.lidar_reflectivity)


# ---------------------------------------------------------------------------------------------
# the whole scenario


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML table into a ``Scenario`` (``ScenarioError`` naming the field)."""

    def bad(msg: str) -> ScenarioError:
        return ScenarioError(f"{source}: {msg}")

    if not isinstance(data, dict):
        raise bad(f"scenario must be a table, got {type(data).__name__}")
    try:
        spec: _ScenarioFile = from_dict(_ScenarioFile, data)
    except ConfigError as exc:
        raise bad(str(exc)) from None
    room = spec.room
    walls = np.array(room.walls, dtype=np.float64)
    obstacles = [_build_obstacle(k, o, bad) for k, o in enumerate(spec.obstacles)]
    line, line_start = _build_line(spec.line, bad)
    st = spec.start
    start = (st.x_m, st.y_m, math.radians(st.theta_deg)) if st is not None else line_start
    spots = [Spot(kind=s.kind, x_m=s.x_m, y_m=s.y_m, radius_m=s.radius_m, note=s.note) for s in spec.spots]

    # map arrays: material 0 = walls, material k+1 = obstacle k
    seg_rows: list[list[float]] = []
    seg_mat: list[int] = []
    n = len(walls)
    for i in range(n):
        j = (i + 1) % n
        seg_rows.append([walls[i, 0], walls[i, 1], walls[j, 0], walls[j, 1]])
        seg_mat.append(0)
    cir_rows: list[list[float]] = []
    cir_mat: list[int] = []
    mat_rgb = [room.wall_rgb]
    mat_h = [room.wall_height_m]
    mat_refl = [0.7]
    for k, ob in enumerate(obstacles):
        mat_rgb.append(ob.rgb)
        mat_h.append(ob.height_m)
        mat_refl.append(ob.lidar_reflectivity)
        if isinstance(ob, PolygonObstacle):
            poly = ob.points
            for i in range(len(poly)):
                j = (i + 1) % len(poly)
                seg_rows.append([poly[i][0], poly[i][1], poly[j][0], poly[j][1]])
                seg_mat.append(k + 1)
        else:
            cir_rows.append([ob.x_m, ob.y_m, ob.radius_m])
            cir_mat.append(k + 1)
    segments = np.array(seg_rows, dtype=np.float64).reshape(-1, 4)
    circles = np.array(cir_rows, dtype=np.float64).reshape(-1, 3)

    scen = Scenario(
        name=spec.name,
        description=spec.description,
        source=source,
        walls=walls,
        wall_rgb=room.wall_rgb,
        wall_height_m=room.wall_height_m,
        floor_rgb=room.floor_rgb,
        floor_texture=room.floor_texture,
        texture_seed=room.texture_seed,
        obstacles=tuple(obstacles),
        line=line,
        line_rgb=spec.line.rgb,
        start_xy_theta=start,
        spots=tuple(spots),
        lidar=spec.lidar,
        camera=spec.camera,
        robot=spec.robot,
        segments=segments,
        circles=circles,
        materials=np.array(seg_mat + cir_mat, dtype=np.int64),
        material_rgb=np.array(mat_rgb, dtype=np.float64),
        material_height_m=np.array(mat_h, dtype=np.float64),
        material_reflectivity=np.array(mat_refl, dtype=np.float64),
    )
    _check_consistency(scen, source)
    return scen


def _check_consistency(s: Scenario, source: str) -> None:
    """Cross-field checks: the start is on the floor, the line and spots are inside the room."""
    if s.lidar.range_min_m >= s.lidar.range_max_m:
        raise ScenarioError(
            f"{source}: lidar.range_min_m = {s.lidar.range_min_m:g} must be below "
            f"lidar.range_max_m = {s.lidar.range_max_m:g}"
        )
    x, y, _th = s.start_xy_theta
    if not s.inside_room(np.array([x]), np.array([y]))[0]:
        raise ScenarioError(f"{source}: start ({x:.2f}, {y:.2f}) is outside room.walls")
    if s.inside_obstacle(np.array([x]), np.array([y]))[0]:
        raise ScenarioError(f"{source}: start ({x:.2f}, {y:.2f}) is inside an obstacle")
    pts = s.line.points
    inside = s.inside_room(pts[:, 0], pts[:, 1])
    if not np.all(inside):
        i = int(np.argmin(inside))
        raise ScenarioError(f"{source}: line point ({pts[i, 0]:.2f}, {pts[i, 1]:.2f}) is outside room.walls")
    for k, sp in enumerate(s.spots):
        if not s.inside_room(np.array([sp.x_m]), np.array([sp.y_m]))[0]:
            raise ScenarioError(f"{source}: spots[{k}] ({sp.x_m:g}, {sp.y_m:g}) is outside room.walls")


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario TOML file; ``None`` = the packaged default course.

    A bare name such as ``"corridor"`` (no suffix, not an existing file) selects a packaged
    scenario (see ``scenario_names()``).
    """
    if path is None:
        path = "default"
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.name == str(path):
        res = resources.files("pacavatar.world").joinpath("scenarios", f"{p.name}.toml")
        if not res.is_file():
            raise ScenarioError(f"{p.name}: no such packaged scenario (known: {', '.join(scenario_names())})")
        text = res.read_text(encoding="utf-8")
        source = f"{p.name}.toml"
    else:
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"{p.name}: cannot read ({exc.strerror or exc})") from exc
        except UnicodeDecodeError:
            raise ScenarioError(f"{p.name}: not a text (TOML) file") from None
        source = p.name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from exc
    return parse_scenario(data, source=source)


def scenario_names() -> list[str]:
    """Names of the packaged scenarios (``load_scenario(name)``)."""
    d = resources.files("pacavatar.world").joinpath("scenarios")
    return sorted(f.name[:-5] for f in d.iterdir() if f.name.endswith(".toml"))
