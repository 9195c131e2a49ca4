"""Obstacle assistance on the robot side: slow down or stop before an obstacle the lidar sees.

Levels (after Double 3's): ``off`` passes the command; ``stop`` passes it until the clearance in
the direction of travel falls to the stopping distance, then stops; ``slow`` scales the speed down
linearly from ``slow_distance_m`` to the stopping distance and stops there. Assistance only ever
reduces the speed of the safety-checked command and keeps its curvature, so turning or reversing
away from an obstacle stays possible.

Clearance model: the footprint is a disc (Create 2, ``robot_radius_m``) moving along the arc the
command describes (``v``, ``omega`` from the wheel PWMs). For each scan point (robot frame, after
the lidar's mounting offset) the travel along that arc before the disc touches the point is found
in closed form: straight, ``s = x - sqrt(r^2 - y^2)`` for ``|y| < r``; on an arc of radius ``R``
about ``(0, R)`` the disc sweeps the annulus ``|d - R| < r`` and touches the point ``Δ`` before
passing it, ``cos Δ = (R^2 + d^2 - r^2) / (2 R d)``. Reversing mirrors the frame; turning on the
spot sweeps nothing new (a disc), so it is never limited. The clearance is the smallest travel.

Stopping distance at speed ``v``: ``stop_distance_m + v * (latency_s + scan age)``: the command
keeps the robot going for the scan's age, a control period and the motors' lag before it stands.
A scan older than ``stale_scan_s`` (or none) is unknown: the speed is capped at
``unknown_speed_mps`` whatever the level (except ``off``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar.msgs import Event, LaserScan, WheelCommand

__all__ = ["ASSIST_LEVELS", "AssistConfig", "AssistOutput", "ObstacleAssist", "free_travel_m"]

ASSIST_LEVELS = ("off", "slow", "stop")
MIN_GAP_M = 0.05  # the footprint keeps at least this much from an obstacle


@dataclass(frozen=True, slots=True)
class AssistConfig:
    level: str = "stop"  # off | slow | stop
    robot_radius_m: float = 0.17
    wheel_base_m: float = 0.235
    speed_at_pwm_255_mps: float = 0.5
    stop_distance_m: float = 0.10  # the gap the robot stops at (>= 5 cm), before the latency term
    slow_distance_m: float = 0.60  # ``slow``: the scaling starts here
    latency_s: float = 0.15  # command-to-standstill: control period + motor lag (the scan's age is added)
    horizon_m: float = 2.0  # clearances beyond this are "clear"
    stale_scan_s: float = 0.5
    unknown_speed_mps: float = 0.08  # the cap when the scan is stale or missing
    event_hold_s: float = 0.5  # a slow-down/stop ends only after this long clear (no flapping events)
    lidar_mount_x_m: float = 0.0
    lidar_mount_y_m: float = 0.0
    lidar_mount_yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.level not in ASSIST_LEVELS:
            raise ValueError(f"assist.level = {self.level!r} must be one of off, slow, stop")
        if self.stop_distance_m < MIN_GAP_M:
            raise ValueError(f"assist.stop_distance_m = {self.stop_distance_m} must be >= {MIN_GAP_M} m")
        if self.slow_distance_m <= self.stop_distance_m:
            raise ValueError("assist.slow_distance_m must be greater than assist.stop_distance_m")
        for name in ("robot_radius_m", "wheel_base_m", "speed_at_pwm_255_mps", "horizon_m", "stale_scan_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"assist.{name} must be > 0")
        for name in ("latency_s", "unknown_speed_mps", "event_hold_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"assist.{name} must be >= 0")


@dataclass(frozen=True, slots=True)
class AssistOutput:
    command: WheelCommand
    scale: float  # 1 = passed, 0 = stopped
    state: str  # "clear" | "slow" | "stop" | "unknown" | "off"
    clearance_m: float  # free travel along the commanded path (inf: clear or not moving)
    bearing_rad: float  # robot frame, CCW from forward, of the point that limits it (nan: none)


def free_travel_m(xs: np.ndarray, ys: np.ndarray, v: float, omega: float, radius_m: float) -> tuple[float, int]:
    """Travel along the arc (``v``, ``omega``) before a disc of ``radius_m`` touches a point.

    Returns (distance, index of the limiting point); (inf, -1) when nothing is in the way.
    Points already inside the disc give 0 unless the motion is a turn on the spot.

    This runs at every control tick on a whole scan: the closed forms are evaluated only on the
    points the disc can touch at all (inside the band ``|y| < r`` ahead, or the annulus
    ``|d - R| < r``), element by element the same operations as over the whole scan, so the same
    bits; the others are ``inf``."""
    n = len(xs)
    if n == 0 or abs(v) < 1e-4:
        return math.inf, -1
    r = radius_m
    if v < 0:  # reversing: mirror the frame front to back (the arc's centre stays)
        xs, v, omega = -xs, -v, -omega
    k = omega / v
    if k < 0:  # a right turn: mirror left to right
        ys, k = -ys, -k
    if k < 1e-3:
        idx = np.flatnonzero((np.abs(ys) < r) & (xs > -r))
        if len(idx) == 0:
            return math.inf, -1
        yi = ys[idx]
        # |y| < r: r^2 - y^2 >= 0 (rounding is monotonic), so no invalid square root
        si = np.maximum(xs[idx] - np.sqrt(r * r - yi * yi), 0.0)
        j = int(np.argmin(si))  # the first of the smallest, as over the whole scan
        return float(si[j]), int(idx[j])
    big_r = 1.0 / k
    qy = ys - big_r
    d = np.hypot(xs, qy)
    inside = np.hypot(xs, ys) < r
    idx = np.flatnonzero((np.abs(d - big_r) < r) & ~inside)
    s = np.full(n, math.inf)
    if len(idx):
        di = d[idx]
        alpha = np.mod(np.arctan2(qy[idx], xs[idx]) + math.pi / 2.0, 2.0 * math.pi)  # travel angle to the point
        cos_d = np.clip((big_r * big_r + di * di - r * r) / (2.0 * big_r * np.maximum(di, 1e-9)), -1.0, 1.0)
        s[idx] = big_r * np.mod(alpha - np.arccos(cos_d), 2.0 * math.pi)
    s[inside] = 0.0
    i = int(np.argmin(s))
    if s[i] == math.inf:
        return math.inf, -1
    return float(s[i]), i


class ObstacleAssist:
    """Pure: feed it scans; it filters the safety layer's output. Events and the minimum
    clearance accumulate until read."""

    def __init__(self, config: AssistConfig = AssistConfig()) -> None:
        self.config = config
        self._xy: tuple[np.ndarray, np.ndarray] | None = None
        self._scan_t_s = -math.inf
        # (v, omega) -> (clearance, bearing) on the current scan: the control runs several times per
        # scan and a held command repeats, so each is computed once per scan (a pure function of both)
        self._clearances: dict[tuple[float, float], tuple[float, float]] = {}
        self._events: list[Event] = []
        self._state = "clear"
        self._clear_since_s: float | None = None
        self.min_clearance_m = math.inf  # along the path, while a motion was asked for
        self.counts = {"slow": 0, "stop": 0, "unknown": 0}
        self.last: AssistOutput | None = None

    def scan(self, scan: LaserScan) -> None:
        """The latest scan: kept as points in the robot frame. A return closer than the scanner's
        minimum range (``-inf``) is something at most that far: it is kept at the minimum range."""
        c = self.config
        r = np.asarray(scan.ranges_m, dtype=np.float64)
        r = np.where(np.isneginf(r), scan.range_min_m, r)
        a = scan.angles_rad
        ok = np.isfinite(r)
        a = a[ok] + math.radians(c.lidar_mount_yaw_deg)
        r = r[ok]
        self._xy = (c.lidar_mount_x_m + r * np.cos(a), c.lidar_mount_y_m + r * np.sin(a))
        self._scan_t_s = scan.t_s
        self._clearances.clear()

    def _speeds(self, cmd: WheelCommand) -> tuple[float, float]:
        c = self.config
        vr = cmd.right_pwm / 255.0 * c.speed_at_pwm_255_mps
        vl = cmd.left_pwm / 255.0 * c.speed_at_pwm_255_mps
        return (vr + vl) / 2.0, (vr - vl) / c.wheel_base_m

    def filter(self, cmd: WheelCommand, now_s: float) -> WheelCommand:
        """The command to send: ``cmd`` (the safety layer's) with its speed reduced as the level says."""
        out = self._filter(cmd, now_s)
        self.last = out
        self._track(out, now_s)
        return out.command

    def _filter(self, cmd: WheelCommand, now_s: float) -> AssistOutput:
        c = self.config
        v, w = self._speeds(cmd)
        if c.level == "off" or abs(v) < 1e-4:
            clear, bearing = self._clearance(v, w)
            return AssistOutput(cmd, 1.0, "off" if c.level == "off" else "clear", clear, bearing)
        age = now_s - self._scan_t_s
        if self._xy is None or age > c.stale_scan_s:
            scale = min(1.0, c.unknown_speed_mps / abs(v))
            return AssistOutput(_scaled(cmd, scale), scale, "unknown" if scale < 1.0 else "clear", math.nan, math.nan)
        clear, bearing = self._clearance(v, w)
        stop_at = c.stop_distance_m + abs(v) * (c.latency_s + max(0.0, age))
        if c.level == "stop":
            scale = 0.0 if clear <= stop_at else 1.0
        else:
            ramp = (clear - c.stop_distance_m) / (c.slow_distance_m - c.stop_distance_m)
            # the speed at which the latency still leaves the stopping distance
            v_lat = (clear - c.stop_distance_m) / max(c.latency_s + max(0.0, age), 1e-3)
            scale = max(0.0, min(1.0, ramp, v_lat / abs(v)))
        state = "clear" if scale >= 1.0 else "stop" if scale <= 0.0 else "slow"
        return AssistOutput(_scaled(cmd, scale), scale, state, clear, bearing)

    def _clearance(self, v: float, w: float) -> tuple[float, float]:
        if self._xy is None:
            return math.inf, math.nan
        got = self._clearances.get((v, w))
        if got is None:
            if len(self._clearances) >= 256:  # no new scan for long (a lost lidar): keep it small
                self._clearances.clear()
            got = self._clearances[(v, w)] = self._clearance_on_scan(v, w)
        return got

    def _clearance_on_scan(self, v: float, w: float) -> tuple[float, float]:
        assert self._xy is not None
        xs, ys = self._xy
        s, i = free_travel_m(xs, ys, v, w, self.config.robot_radius_m)
        if i < 0 or s > self.config.horizon_m:
            return math.inf, math.nan
        return s, math.atan2(ys[i], xs[i])

    def _track(self, out: AssistOutput, now_s: float) -> None:
        if math.isfinite(out.clearance_m):  # finite only while a motion is asked for
            self.min_clearance_m = min(self.min_clearance_m, out.clearance_m)
        new = out.state if out.state in ("slow", "stop", "unknown") else "clear"
        if new == self._state:
            self._clear_since_s = None
            return
        if new == "clear" or (self._state == "stop" and new == "slow"):
            # relaxing: only after it has held, so a jittery command does not flap the events
            if self._clear_since_s is None:
                self._clear_since_s = now_s
            if now_s - self._clear_since_s < self.config.event_hold_s:
                return
        self._clear_since_s = None
        if self._state != "clear":
            self._event(now_s, f"assist.{self._state}_end", out.clearance_m)
        self._state = new
        if new != "clear":
            self.counts[new] += 1
            self._event(now_s, f"assist.{new}_start", out.clearance_m)

    def _event(self, t_s: float, kind: str, clearance_m: float) -> None:
        cl = clearance_m if math.isfinite(clearance_m) else None
        detail = f"clearance {cl * 100:.0f} cm" if cl is not None else "clearance unknown"
        self._events.append(Event(t_s=t_s, kind=kind, detail=detail, source="assist", data={"clearance_m": cl}))

    def events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    def status(self, t_s: float) -> dict[str, Any]:
        """What the operator side needs (the belt) and the recording keeps: JSON-able."""
        o = self.last

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "t_s": float(t_s),
            "level": self.config.level,
            "state": o.state if o is not None else "clear",
            "scale": float(o.scale) if o is not None else 1.0,
            "clearance_m": num(o.clearance_m) if o is not None else None,
            "bearing_deg": num(math.degrees(o.bearing_rad)) if o is not None else None,
            "min_clearance_m": num(self.min_clearance_m),
            "slow_downs": self.counts["slow"],
            "stops": self.counts["stop"],
        }


def _scaled(cmd: WheelCommand, scale: float) -> WheelCommand:
    if scale >= 1.0:
        return cmd
    return WheelCommand(
        t_s=cmd.t_s, seq=cmd.seq, right_pwm=int(round(cmd.right_pwm * scale)), left_pwm=int(round(cmd.left_pwm * scale))
    )
