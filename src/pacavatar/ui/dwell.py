"""Dwell targets: operating the display by gaze alone (a pure, clock-driven state machine).

The patient cannot click, so every control on the display is a *dwell target*: looking at it long
enough activates it. The timing follows OptiKey's published practice for dwell ("fixation")
selection, where a selection has two stages:

* **lock-on**: the gaze must stay on the target for ``lock_on_ms`` (OptiKey's default 250 ms)
  before the dwell starts, so a glance passing over a target does nothing;
* **dwell**: then for the target's dwell time (OptiKey lets the user set the completion time; here
  450-1,500 ms, default 1,000 ms), shown as a fill that grows from 0 to 1. STOP has a shorter dwell
  (``stop_dwell_ms``, 700 ms): stopping must be quick; 500 ms gave 1.7 false stops per 10 minutes
  of natural viewing while driving (reading the STOP label), 700 ms meets the goal of at most one
  false activation per 10 minutes (``bench/bench_dwell.py``);
* leaving the target resets its dwell at once (here there is no "time to live" of an incomplete
  dwell: a reset is the safer choice when a target moves a robot); after an activation the same
  target must be left before it can activate again, and ``refractory_ms`` pass during which no
  target activates at all (no double activation, no cascade into a neighbour).

Gaze loss: invalid samples (blinks, the tracker losing the eyes) or no samples at all for more than
``gaze_lost_ms`` (150 ms) mean the gaze is *lost*: shown on the display, it resets every dwell and
never activates anything. Looking away from the screen (gaze off the display, or lost) for longer
than ``look_away_stop_ms`` while driving asks for a stop, once per look-away (only once a gaze
sample has been seen: a display without an eye tracker never stops the robot).

Point targets (``DwellTarget.point``, the floor of the camera view in waypoint mode) need the gaze
to stay within ``point_radius`` of where it locked on, as OptiKey's point selection keeps a
fixation within a radius; the activation carries the mean gaze point of the dwell.

Coordinates: gaze and rectangles are normalised to the whole display ((0, 0) top-left, (1, 1)
bottom-right). ``display_to_camera`` maps a display point into the camera view's image.

No threads, no I/O: feed ``step(t_s, x, y, valid)`` for each gaze sample and ``step(t_s)`` when
time passes without one; both return the activations that happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Activation",
    "DwellConfig",
    "DwellMachine",
    "DwellTarget",
    "DWELL_MAX_MS",
    "DWELL_MIN_MS",
    "LOOK_AWAY",
    "Rect",
    "display_to_camera",
]

DWELL_MIN_MS = 450.0
DWELL_MAX_MS = 1500.0
"""The range a dwell time may be set in (OptiKey's practice: quick users near 0.5 s, slow ones 1.5 s)."""

LOOK_AWAY = "look_away"
"""The ``Activation.name`` of a look-away stop request (not a target)."""


@dataclass(frozen=True, slots=True)
class Rect:
    """A rectangle in normalised display coordinates: left ``x``, top ``y``, width ``w``, height ``h``."""

    x: float
    y: float
    w: float
    h: float

    def __post_init__(self) -> None:
        vals = (self.x, self.y, self.w, self.h)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"rectangle fields must be finite, got {vals}")
        if not (self.w > 0 and self.h > 0):
            raise ValueError(f"rectangle width and height must be > 0, got {self.w} x {self.h}")

    def contains(self, x: float, y: float) -> bool:
        return self.x <= x <= self.x + self.w and self.y <= y <= self.y + self.h

    def to_dict(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "w": self.w, "h": self.h}


def display_to_camera(x: float, y: float, camera_rect: Rect) -> tuple[float, float] | None:
    """A display point -> normalised camera image coordinates (0..1, origin top-left), or None
    when the point is outside the camera view (or not finite)."""
    if not (math.isfinite(x) and math.isfinite(y)) or not camera_rect.contains(x, y):
        return None
    u = (x - camera_rect.x) / camera_rect.w
    v = (y - camera_rect.y) / camera_rect.h
    return min(1.0, max(0.0, u)), min(1.0, max(0.0, v))


@dataclass(frozen=True, slots=True)
class DwellTarget:
    """One dwell target: its ``name`` (what an activation says), ``rect`` on the display, the text
    on it, its own dwell time (None: the config's), and whether it is a point target."""

    name: str
    rect: Rect
    label: str = ""
    dwell_ms: float | None = None
    point: bool = False

    def __post_init__(self) -> None:
        if not self.name or self.name == LOOK_AWAY:
            raise ValueError(f"a dwell target needs a name other than '' and {LOOK_AWAY!r}, got {self.name!r}")


@dataclass(frozen=True, slots=True)
class DwellConfig:
    lock_on_ms: float = 250.0  # OptiKey: gaze on a key this long before its fixation starts
    dwell_ms: float = 1000.0  # after lock-on, until activation (the fill goes 0 -> 1)
    stop_dwell_ms: float = 700.0  # STOP's own, shorter dwell (500 ms: 1.7 false stops per 10 min, bench_dwell)
    refractory_ms: float = 1000.0  # after an activation no target activates
    gaze_lost_ms: float = 150.0  # no valid sample for longer than this: the gaze is lost
    look_away_stop_ms: float = 2000.0  # off the display or lost this long while driving -> stop (inf: never)
    point_radius: float = 0.03  # a point target's gaze stays this close (normalised, per axis) to its lock-on

    def __post_init__(self) -> None:
        for name in ("lock_on_ms", "refractory_ms", "gaze_lost_ms", "look_away_stop_ms", "point_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v < 0:
                raise ValueError(f"dwell.{name} must be a number >= 0, got {v!r}")
        for name in ("lock_on_ms", "refractory_ms", "gaze_lost_ms", "point_radius"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"dwell.{name} must be finite, got {getattr(self, name)!r}")
        for name in ("dwell_ms", "stop_dwell_ms"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not DWELL_MIN_MS <= v <= DWELL_MAX_MS:
                raise ValueError(f"dwell.{name} must be in {DWELL_MIN_MS:g}..{DWELL_MAX_MS:g} ms, got {v!r}")
        if self.look_away_stop_ms <= self.gaze_lost_ms:
            raise ValueError(
                f"dwell.look_away_stop_ms ({self.look_away_stop_ms:g}) must be longer than "
                f"dwell.gaze_lost_ms ({self.gaze_lost_ms:g})"
            )


@dataclass(frozen=True, slots=True)
class Activation:
    """A target activated at ``t_s`` (or ``name == LOOK_AWAY``: a stop request); ``x, y`` the mean
    gaze point of the dwell (display coordinates; for a look-away, the last point seen or NaN)."""

    t_s: float
    name: str
    x: float
    y: float
    dwell_ms: float


class DwellMachine:
    """The dwell state of a set of targets, advanced by gaze samples and time.

    ``step(t_s, x, y, valid)`` feeds a sample, ``step(t_s)`` only moves the clock; time never goes
    backwards (a sample stamped before the newest time seen counts as of that time).
    ``set_enabled`` turns targets on and off (a disabled target is drawn dimmed and never
    activates), ``set_driving`` arms the look-away stop.
    ``snapshot()`` is what the display draws.
    """

    def __init__(self, targets: tuple[DwellTarget, ...] | list[DwellTarget], config: DwellConfig | None = None) -> None:
        self.config = config or DwellConfig()
        names = [t.name for t in targets]
        if len(set(names)) != len(names):
            raise ValueError(f"dwell target names must be unique, got {names}")
        self.targets: dict[str, DwellTarget] = {t.name: t for t in targets}
        self._enabled: dict[str, bool] = dict.fromkeys(names, True)
        self._now = -math.inf
        self._last_valid_t = -math.inf  # the last valid sample
        self._on_display_t = -math.inf  # the last valid sample on the display
        self._lost = True  # until a first valid sample
        self._last_xy = (math.nan, math.nan)
        self._cand: str | None = None  # the target under the gaze
        self._cand_t0 = 0.0  # since when (continuously; never before the refractory's end)
        self._anchor = (0.0, 0.0)  # a point target's lock-on point
        self._sum = [0.0, 0.0, 0]  # the gaze points since the candidate's start
        self._refractory_until = -math.inf
        self._spent: str | None = None  # the target just activated: leave it before it can dwell again
        self._driving = False
        self._driving_t0 = 0.0
        self._look_away_sent = False
        self.activations = 0
        self.samples = 0
        self.invalid_samples = 0
        self.lost_episodes = 0  # times the gaze was lost after having been found

    # -- settings ---------------------------------------------------------------------------------
    def set_enabled(self, name: str, enabled: bool) -> None:
        if name not in self.targets:
            raise KeyError(f"no dwell target {name!r}")
        self._enabled[name] = bool(enabled)
        if not enabled and self._cand == name:
            self._reset()

    def enabled(self, name: str) -> bool:
        return self._enabled[name]

    def set_driving(self, driving: bool, t_s: float) -> None:
        """Driving (armed, clutch in drive): the look-away stop is armed from ``t_s``."""
        if driving and not self._driving:
            self._driving_t0 = t_s
            self._look_away_sent = False
        self._driving = bool(driving)

    def dwell_ms(self, name: str) -> float:
        t = self.targets[name]
        if t.dwell_ms is not None:
            return float(t.dwell_ms)
        return self.config.stop_dwell_ms if name == "stop" else self.config.dwell_ms

    # -- the clock and the samples ----------------------------------------------------------------
    def step(self, t_s: float, x: float | None = None, y: float | None = None, valid: bool = True) -> list[Activation]:
        """Advance to ``t_s`` (session seconds), with a gaze sample if ``x`` and ``y`` are given."""
        t = float(t_s)
        if not math.isfinite(t):
            return []
        t = max(t, self._now)  # a sample stamped before the newest time seen counts as now
        self._now = t
        out: list[Activation] = []
        if x is not None and y is not None:
            self.samples += 1
            fx, fy = float(x), float(y)
            if valid and math.isfinite(fx) and math.isfinite(fy):
                self._sample(t, fx, fy, out)
            else:
                self.invalid_samples += 1
        self._check_lost(t)
        self._check_look_away(t, out)
        return out

    def _sample(self, t: float, x: float, y: float, out: list[Activation]) -> None:
        self._last_valid_t = t
        self._lost = False
        self._last_xy = (x, y)
        if 0.0 <= x <= 1.0 and 0.0 <= y <= 1.0:
            self._on_display_t = t
            self._look_away_sent = False
        hit = self._hit(x, y)
        if hit != self._spent:
            self._spent = None  # left the target just activated: it may dwell again
        if hit is None or hit == self._spent:
            self._reset()
            return
        r = self.config.point_radius
        moved = abs(x - self._anchor[0]) > r or abs(y - self._anchor[1]) > r
        if hit != self._cand or (self.targets[hit].point and moved):
            self._cand = hit
            self._cand_t0 = t
            self._anchor = (x, y)
            self._sum = [0.0, 0.0, 0]
        self._sum[0] += x
        self._sum[1] += y
        self._sum[2] += 1
        start = max(self._cand_t0, self._refractory_until)
        need_s = (self.config.lock_on_ms + self.dwell_ms(hit)) * 1e-3
        if t - start >= need_s - 1e-9:
            n = self._sum[2]
            out.append(Activation(t, hit, self._sum[0] / n, self._sum[1] / n, self.dwell_ms(hit)))
            self.activations += 1
            self._refractory_until = t + self.config.refractory_ms * 1e-3
            self._spent = hit
            self._reset()

    def _hit(self, x: float, y: float) -> str | None:
        # point targets are checked last: a button drawn over the camera view wins
        hits = [n for n, tg in self.targets.items() if self._enabled[n] and tg.rect.contains(x, y)]
        if not hits:
            return None
        hits.sort(key=lambda n: self.targets[n].point)
        return hits[0]

    def _reset(self) -> None:
        self._cand = None
        self._sum = [0.0, 0.0, 0]

    def _check_lost(self, t: float) -> None:
        if not self._lost and (t - self._last_valid_t) * 1000.0 > self.config.gaze_lost_ms:
            self._lost = True
            self.lost_episodes += 1
        if self._lost:
            self._reset()  # (the target just activated stays spent: a blink is not leaving it)

    def _check_look_away(self, t: float, out: list[Activation]) -> None:
        if not self._driving or self._look_away_sent or self.samples == 0:
            return  # (no gaze source at all, no sample ever: nothing to look away from)
        since = max(self._on_display_t, self._driving_t0)
        if (t - since) * 1000.0 > self.config.look_away_stop_ms:
            self._look_away_sent = True
            out.append(Activation(t, LOOK_AWAY, self._last_xy[0], self._last_xy[1], 0.0))

    # -- what the display draws -------------------------------------------------------------------
    @property
    def gaze_lost(self) -> bool:
        return self._lost

    def fill(self, name: str) -> float:
        """The target's dwell progress, 0 (not locked on) .. 1 (activating)."""
        if self._cand != name or self._lost:
            return 0.0
        start = max(self._cand_t0, self._refractory_until) + self.config.lock_on_ms * 1e-3
        return min(1.0, max(0.0, (self._now - start) / (self.dwell_ms(name) * 1e-3)))

    def locked(self) -> str | None:
        """The target the gaze has locked on (its dwell is running), or None."""
        if self._cand is None or self._lost:
            return None
        start = max(self._cand_t0, self._refractory_until)
        return self._cand if self._now - start >= self.config.lock_on_ms * 1e-3 - 1e-9 else None

    def snapshot(self) -> dict[str, Any]:
        t = self._now
        return {
            "gaze_lost": self._lost,
            "candidate": None if self._lost else self._cand,
            "locked": self.locked(),
            "fill": {n: self.fill(n) for n in self.targets},
            "refractory": t < self._refractory_until,
            "driving": self._driving,
            "off_display_s": None if not math.isfinite(self._on_display_t) else max(0.0, t - self._on_display_t),
            "activations": self.activations,
            "lost_episodes": self.lost_episodes,
        }
