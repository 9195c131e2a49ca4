"""What happened in a session, as numbers: the line-tracing score and the streams behind the report.

``SessionMetrics`` is a bus subscriber (``on_message``), so it works the same in a live session, in
the lockstep runner, and fed from a recording. Lateral deviation is the signed distance of the
robot's centre (ground truth) from the red line, left of the direction of travel positive, scored
only while driving.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.msgs import BaseState, BeltPattern, CenterOfGravity, Event, GazeSample, Odometry, Pose2D, WheelCommand

__all__ = ["SessionMetrics", "LineScore", "cog_spectrum"]


@dataclass
class LineScore:
    mean_abs_m: float
    rms_m: float
    p95_m: float
    max_m: float
    within_5cm_pct: float
    within_10cm_pct: float
    departures: int
    completion_time_s: float | None  # time from the start of driving to one full lap
    progress_pct: float  # of one lap, at the end of the session
    collisions: int
    distance_m: float
    samples: int
    drive_s: float = 0.0  # time from the first to the last scored pose while driving
    mean_speed_mps: float = math.nan  # distance_m / drive_s: the robot's mean speed over the ground
    progress_laps: float = 0.0  # unwrapped progress along the closed line, in laps (progress_pct / 100)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def detrend_linear(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """``x`` minus its least-squares straight line along ``axis`` (what ``scipy.signal.detrend``
    with ``type="linear"`` gives, to rounding; numpy only: importing scipy.signal costs the report
    a quarter of its time)."""
    xm = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    n = xm.shape[-1]
    out = xm - xm.mean(axis=-1, keepdims=True)
    if n > 1:
        t = np.arange(n, dtype=float) - 0.5 * (n - 1)  # centred: the slope fit is independent of the mean
        out = out - (out @ t)[..., None] / float(t @ t) * t
    return np.moveaxis(out, -1, axis)


def welch_psd(x: np.ndarray, fs_hz: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch's one-sided power spectral density (``scipy.signal.welch`` with its defaults and
    ``detrend="linear"``: periodic Hann window, half-overlapping segments, each detrended, density
    scaling, the mean over segments), in numpy. ``nperseg <= len(x)``."""
    x = np.asarray(x, dtype=float)
    step = nperseg - nperseg // 2
    n_seg = (len(x) - nperseg) // step + 1
    seg = x[np.arange(nperseg)[None, :] + step * np.arange(n_seg)[:, None]]
    win = 0.5 - 0.5 * np.cos(2.0 * math.pi * np.arange(nperseg) / nperseg)
    X = np.fft.rfft(detrend_linear(seg) * win, axis=-1)
    P = (X.real**2 + X.imag**2) / (fs_hz * float(win @ win))
    P[:, 1 : None if nperseg % 2 else -1] *= 2.0  # the one-sided spectrum (the Nyquist bin once)
    return np.fft.rfftfreq(nperseg, 1.0 / fs_hz), P.mean(axis=0)


def cog_spectrum(t: np.ndarray, x: np.ndarray, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Welch power spectral density of a centre-of-gravity trace (detrended), (f, psd)."""
    if len(x) < 64:
        return np.zeros(0), np.zeros(0)
    nper = int(min(len(x), max(256, 2 ** int(math.log2(fs_hz * 8)))))
    return welch_psd(np.asarray(x, dtype=float) - np.mean(x), fs_hz, nper)


class SessionMetrics:
    def __init__(self, scenario: Any, line: Any, departure_m: float = 0.10, rejoin_m: float = 0.07) -> None:
        self.scenario = scenario
        self.line = line
        self.departure_m = departure_m
        self.rejoin_m = rejoin_m
        self.drive_t0: float | None = None
        self.pose: list[tuple[float, float, float, float, float, float]] = []  # t, x, y, th, lat, s
        self.cog: list[tuple[float, float, float, float, float, bool]] = []
        self.cmd: list[tuple[float, int, int]] = []
        self.cmd_sent: list[tuple[float, int, int]] = []
        self.belt: list[tuple[float, np.ndarray]] = []
        self.sensitivity: list[tuple[float, float, float, float]] = []
        self.events: list[Event] = []
        self.base_modes: list[tuple[float, int]] = []
        self.counts: dict[str, int] = {}
        self.line_seen: list[tuple[float, bool]] = []
        self.slam_pose: list[tuple[float, float, float, float]] = []
        self.gaze: list[GazeSample] = []
        self.last_frame: Any = None
        self.slam_map: Any = None
        self.odom: list[tuple[float, float, float, float]] = []
        self.collisions = 0
        # obstacle assistance (robot/assist and assist.* events)
        self.assist_level: str | None = None
        self.min_clearance_m = math.inf  # free travel along the commanded path, smallest seen
        self.assist_slow_downs = 0
        self.assist_stops = 0
        self.score: LineScore | None = None
        self.extra: dict[str, Any] = {}
        self._takers = self._make_takers()

    def drive_started(self, t_s: float) -> None:
        self.drive_t0 = t_s

    def on_message(self, topic: str, msg: Any) -> None:
        counts = self.counts
        counts[topic] = counts.get(topic, 0) + 1
        take = self._takers.get(topic)
        if take is not None:
            take(msg)

    def _make_takers(self) -> dict[str, Callable[[Any], None]]:
        """What each topic's message adds (one look-up per message: the session's hottest subscriber
        with the recorder); a message of another type than its topic's is only counted."""
        return {
            keys.WORLD_POSE: self._take_pose,
            keys.OPERATOR_COG: self._take_cog,
            keys.BASE_CMD: self._take_cmd,
            keys.BASE_CMD_SENT: self._take_cmd_sent,
            keys.BELT_PATTERN: self._take_belt,
            keys.OPERATOR_SENSITIVITY: self._take_sensitivity,
            keys.EVENTS: self._take_event,
            keys.ROBOT_ASSIST: self._take_assist,
            keys.BASE_STATE: self._take_base_state,
            keys.OPERATOR_GAZE: self._take_gaze,
            keys.CAMERA_IMAGE: self._take_frame,
            keys.SLAM_POSE: self._take_slam_pose,
            keys.SLAM_MAP: self._take_map,
            keys.BASE_ODOM: self._take_odom,
            keys.LINE_OBSERVATION: self._take_line_seen,
        }

    def _take_pose(self, msg: Any) -> None:
        if isinstance(msg, Pose2D):
            s, lat, _ = self.line.project(msg.x_m, msg.y_m)
            self.pose.append((msg.t_s, msg.x_m, msg.y_m, msg.theta_rad, lat, s))

    def _take_cog(self, msg: Any) -> None:
        if isinstance(msg, CenterOfGravity):
            self.cog.append((msg.t_s, msg.x_m, msg.y_m, msg.nx, msg.ny, msg.valid))

    def _take_cmd(self, msg: Any) -> None:
        if isinstance(msg, WheelCommand):
            self.cmd.append((msg.t_s, msg.right_pwm, msg.left_pwm))

    def _take_cmd_sent(self, msg: Any) -> None:
        if isinstance(msg, WheelCommand):
            self.cmd_sent.append((msg.t_s, msg.right_pwm, msg.left_pwm))

    def _take_belt(self, msg: Any) -> None:
        if isinstance(msg, BeltPattern):
            self.belt.append((msg.t_s, np.asarray(msg.intensities)))

    def _take_sensitivity(self, msg: Any) -> None:
        if isinstance(msg, dict):
            self.sensitivity.append(
                (msg["t_s"], msg.get("gain", 1.0), msg.get("dead_zone", 0.0), msg.get("smoothing", 0.0))
            )

    def _take_event(self, msg: Any) -> None:
        if isinstance(msg, Event):
            self.events.append(msg)
            if msg.kind == "world.collision":
                self.collisions += 1
            elif msg.kind == "assist.slow_start":
                self.assist_slow_downs += 1
            elif msg.kind == "assist.stop_start":
                self.assist_stops += 1

    def _take_assist(self, msg: Any) -> None:
        if isinstance(msg, dict):
            self.assist_level = msg.get("level")
            m = msg.get("min_clearance_m")
            if m is not None:
                self.min_clearance_m = min(self.min_clearance_m, float(m))

    def _take_base_state(self, msg: Any) -> None:
        if isinstance(msg, BaseState) and (not self.base_modes or self.base_modes[-1][1] != msg.mode):
            self.base_modes.append((msg.t_s, msg.mode))

    def _take_gaze(self, msg: Any) -> None:
        if isinstance(msg, GazeSample):
            self.gaze.append(msg)

    def _take_frame(self, msg: Any) -> None:
        self.last_frame = msg

    def _take_slam_pose(self, msg: Any) -> None:
        if isinstance(msg, Pose2D):
            self.slam_pose.append((msg.t_s, msg.x_m, msg.y_m, msg.theta_rad))

    def _take_map(self, msg: Any) -> None:
        self.slam_map = msg

    def _take_odom(self, msg: Any) -> None:
        if isinstance(msg, Odometry) and (not self.odom or msg.t_s - self.odom[-1][0] >= 0.1):
            self.odom.append((msg.t_s, msg.x_m, msg.y_m, msg.theta_rad))

    def _take_line_seen(self, msg: Any) -> None:
        if isinstance(msg, dict):
            self.line_seen.append((msg["t_s"], bool(msg["visible"])))

    # -- arrays -----------------------------------------------------------------------------------
    def pose_array(self) -> np.ndarray:
        return np.asarray(self.pose, dtype=np.float64).reshape(-1, 6)

    def cog_array(self) -> np.ndarray:
        return np.asarray(self.cog, dtype=np.float64).reshape(-1, 6)

    def driving_mask(self, t: np.ndarray) -> np.ndarray:
        t0 = self.drive_t0 if self.drive_t0 is not None else np.inf
        return t >= t0

    def finish(self, t_end: float, world: Any = None) -> LineScore:
        if world is not None:
            self.collisions = max(self.collisions, int(getattr(world, "collisions", 0)))
        P = self.pose_array()
        drive = self.driving_mask(P[:, 0]) if len(P) else np.zeros(0, bool)
        D = P[drive]
        if len(D) == 0:
            self.score = LineScore(*(math.nan,) * 5, 0.0, 0, None, 0.0, self.collisions, 0.0, 0)  # never drove
            return self.score
        lat = np.abs(D[:, 4])
        # Departures: leaving beyond departure_m, counted again only after rejoining within rejoin_m.
        departures = 0
        out = False
        for v in lat:
            if not out and v > self.departure_m:
                departures += 1
                out = True
            elif out and v < self.rejoin_m:
                out = False
        # Progress along the closed line, unwrapped, from where driving started.
        L = float(self.line.length_m)
        ds = np.diff(D[:, 5])
        ds = (ds + L / 2) % L - L / 2
        prog = np.concatenate([[0.0], np.cumsum(ds)])
        done = np.nonzero(prog >= L)[0]
        completion = float(D[done[0], 0] - D[0, 0]) if len(done) else None
        dist = float(np.sum(np.hypot(np.diff(D[:, 1]), np.diff(D[:, 2]))))
        drive_s = float(D[-1, 0] - D[0, 0])
        self.score = LineScore(
            mean_abs_m=float(lat.mean()),
            rms_m=float(np.sqrt(np.mean(lat**2))),
            p95_m=float(np.percentile(lat, 95)),
            max_m=float(lat.max()),
            within_5cm_pct=float(100.0 * np.mean(lat <= 0.05)),
            within_10cm_pct=float(100.0 * np.mean(lat <= 0.10)),
            departures=departures,
            completion_time_s=completion,
            progress_pct=float(100.0 * prog[-1] / L),
            collisions=self.collisions,
            distance_m=dist,
            samples=int(len(D)),
            drive_s=drive_s,
            mean_speed_mps=dist / drive_s if drive_s > 0 else math.nan,
            progress_laps=float(prog[-1] / L),
        )
        return self.score

    def cog_spectrum(self, axis: int = 0, mat_rate_hz: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
        C = self.cog_array()
        if len(C) == 0:
            return np.zeros(0), np.zeros(0)
        m = self.driving_mask(C[:, 0]) & (C[:, 5] > 0)
        return cog_spectrum(C[m, 0], C[m, 1 + axis], mat_rate_hz)

    def tremor_peak_hz(
        self, band: tuple[float, float] = (2.5, 12.0), mat_rate_hz: float = 100.0
    ) -> tuple[float, float]:
        """(frequency of the largest spectral peak in ``band``, its power ratio to the band median)."""
        best = (math.nan, 0.0)
        for axis in (0, 1):
            f, p = self.cog_spectrum(axis, mat_rate_hz)
            if len(f) == 0:
                continue
            sel = (f >= band[0]) & (f <= band[1])
            if not sel.any():
                continue
            i = int(np.argmax(p[sel]))
            ratio = float(p[sel][i] / max(np.median(p[sel]), 1e-30))
            if ratio > best[1]:
                best = (float(f[sel][i]), ratio)
        return best


def to_world(traj: np.ndarray, start_xyt: tuple[float, float, float]) -> np.ndarray:
    """Map-/odometry-frame poses (n, 4: t, x, y, theta) into the world frame, whose origin is the
    robot's start pose (SLAM and odometry both start at (0, 0, 0) where the robot started)."""
    x0, y0, t0 = start_xyt
    c, s = math.cos(t0), math.sin(t0)
    out = traj.copy()
    out[:, 1] = x0 + c * traj[:, 1] - s * traj[:, 2]
    out[:, 2] = y0 + s * traj[:, 1] + c * traj[:, 2]
    out[:, 3] = traj[:, 3] + t0
    return out


def trajectory_error(est_world: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Absolute position error of an estimate (t, x, y, th) against ground truth (t, x, y, th),
    ground truth interpolated at the estimate's times: RMS, mean, max (m), and final."""
    if len(est_world) == 0 or len(truth) < 2:
        return {"rms_m": math.nan, "mean_m": math.nan, "max_m": math.nan, "final_m": math.nan}
    gx = np.interp(est_world[:, 0], truth[:, 0], truth[:, 1])
    gy = np.interp(est_world[:, 0], truth[:, 0], truth[:, 2])
    e = np.hypot(est_world[:, 1] - gx, est_world[:, 2] - gy)
    return {
        "rms_m": float(np.sqrt(np.mean(e**2))),
        "mean_m": float(e.mean()),
        "max_m": float(e.max()),
        "final_m": float(e[-1]),
    }
