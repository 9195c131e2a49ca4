"""Has the operator held a posture steady? The detector behind the adaptive calibration.

The adaptive calibration script (``CalibrationScript`` in ``nodes/assembly.py``) ends a posture
phase (neutral, forward, back, left, right) as soon as the operator has *held the posture steady*
for ``hold_s``, instead of after a fixed time. What "steady" means here, on the centre of gravity
(CoG, metres, mattress frame: x to the operator's right, y forward):

* **the slow CoG is at rest.** The CoG is averaged over windows of ``smooth_s`` that slide by half
  their length across the last ``hold_s``; the posture is steady when no two windows' means lie
  more than ``radius_m`` apart (the slow CoG moved less than that during the hold). Averaging
  over ``smooth_s`` (0.5 s: two periods and more of a 4-12 Hz tremor) removes a tremor's
  oscillation and the fast part of postural sway, which a patient cannot hold still; a voluntary
  lean (centimetres in about a second) moves the windows' means far more than ``radius_m``.
* **the whole hold is seen**: samples cover ``hold_s`` with no gap over ``max_gap_s``, and every
  sample is valid (someone on the mattress). An invalid sample or a gap starts the hold again.
* **a lean phase has leant**: the hold's mean lies at least ``min_lean_m`` from the neutral
  posture in the phase's direction (forward +y, back -y, right +x, left -x), so an operator who
  has not yet started to move (still steady at neutral) does not end the phase.

Pure: no devices, no bus; fed one sample at a time (``add``), on any clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["LEAN_DIRECTIONS", "SteadyHold", "SteadyHoldConfig"]

LEAN_DIRECTIONS: dict[str, tuple[float, float]] = {
    "forward": (0.0, 1.0),
    "back": (0.0, -1.0),
    "left": (-1.0, 0.0),
    "right": (1.0, 0.0),
}
"""The unit direction of each lean phase in the mattress frame (x right, y forward)."""


@dataclass(frozen=True, slots=True)
class SteadyHoldConfig:
    """When a posture counts as held (see the module's text)."""

    hold_s: float = 1.5  # the posture held steady this long ends the phase
    smooth_s: float = 0.5  # the averaging window of the slow CoG (removes tremor and fast sway)
    radius_m: float = 0.01  # the windows' means at most this far apart
    min_lean_m: float = 0.015  # a lean phase: the hold at least this far from neutral in its direction
    max_gap_s: float = 0.25  # a longer pause between samples starts the hold again

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("hold_s", 0.2, 60.0),
            ("smooth_s", 0.02, 10.0),
            ("radius_m", 0.0, 0.2),
            ("min_lean_m", -1.0, 0.5),
            ("max_gap_s", 0.001, 10.0),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo < v <= hi):
                raise ValueError(f"{name} = {v} is out of range ({lo:g}, {hi:g}]")
        if self.smooth_s > self.hold_s:
            raise ValueError(f"smooth_s = {self.smooth_s} must be at most hold_s = {self.hold_s}")


class SteadyHold:
    """One phase's steady-hold detector: ``reset`` at the phase's start, ``add`` each CoG; ``add``
    returns True once the posture has been held (and ``window()`` gives the held samples)."""

    def __init__(self, config: SteadyHoldConfig = SteadyHoldConfig()) -> None:
        self.config = config
        self._t: deque[float] = deque()
        self._xy: deque[tuple[float, float]] = deque()
        self._direction: tuple[float, float] | None = None
        self._neutral = (0.0, 0.0)
        self.held = False
        self.restarts = 0  # holds broken by an invalid sample or a gap

    def reset(self, direction: tuple[float, float] | None = None, neutral_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """A new phase: ``direction`` is the lean's unit direction (None: hold anywhere, the
        neutral phase), ``neutral_xy`` the neutral posture the lean is measured from."""
        self._t.clear()
        self._xy.clear()
        self._direction = direction
        self._neutral = (float(neutral_xy[0]), float(neutral_xy[1]))
        self.held = False

    def add(self, t_s: float, x_m: float, y_m: float, valid: bool = True) -> bool:
        """One CoG sample (times increasing). True once the posture is held."""
        if self.held:
            return True
        if not (valid and math.isfinite(t_s) and math.isfinite(x_m) and math.isfinite(y_m)):
            self._restart()
            return False
        if self._t and t_s - self._t[-1] > self.config.max_gap_s:
            self._restart()
        self._t.append(float(t_s))
        self._xy.append((float(x_m), float(y_m)))
        start = t_s - self.config.hold_s
        while len(self._t) > 1 and self._t[1] <= start:  # keep one sample at or before the hold's start
            self._t.popleft()
            self._xy.popleft()
        if self._t[0] > start + 1e-9:
            return False  # the hold is not yet covered
        self.held = self._steady(t_s)
        return self.held

    def progress(self) -> float:
        """How far the current hold has come, 0..1 (1 once held), for the display: the span of the
        latest ``smooth_s`` windows (sliding by half their length, newest first) whose means stay
        within ``radius_m`` of each other and, in a lean phase, lean at least ``min_lean_m``, over
        ``hold_s``. Below 1 until ``add`` says held."""
        if self.held:
            return 1.0
        cfg = self.config
        if len(self._t) < 2 or self._t[-1] - self._t[0] < cfg.smooth_s:
            return 0.0
        t = np.asarray(self._t)
        xy = np.asarray(self._xy)
        step = cfg.smooth_s / 2.0
        kept: list[np.ndarray] = []
        start = t[-1] - cfg.smooth_s
        oldest = t[-1]
        while start >= t[0] - 1e-9:
            sel = (t >= start) & (t <= start + cfg.smooth_s)
            m = xy[sel].mean(axis=0)
            if self._direction is not None:
                d = self._direction
                if (m[0] - self._neutral[0]) * d[0] + (m[1] - self._neutral[1]) * d[1] < cfg.min_lean_m:
                    break
            if any(math.hypot(m[0] - k[0], m[1] - k[1]) > cfg.radius_m for k in kept):
                break
            kept.append(m)
            oldest = start
            start -= step
        return min(0.99, max(0.0, float(t[-1] - oldest) / cfg.hold_s))

    def window(self) -> np.ndarray:
        """The samples of the current hold, ``(n, 2)`` (x, y)."""
        return np.asarray(self._xy, dtype=np.float64).reshape(-1, 2)

    def _restart(self) -> None:
        if self._t:
            self.restarts += 1
        self._t.clear()
        self._xy.clear()

    def _steady(self, t_end: float) -> bool:
        cfg = self.config
        t = np.asarray(self._t)
        xy = np.asarray(self._xy)
        mean = xy.mean(axis=0)
        if self._direction is not None:
            d = self._direction
            lean = (mean[0] - self._neutral[0]) * d[0] + (mean[1] - self._neutral[1]) * d[1]
            if lean < cfg.min_lean_m:
                return False
        step = cfg.smooth_s / 2.0
        n_windows = int(math.floor((cfg.hold_s - cfg.smooth_s) / step + 1e-9)) + 1
        starts = t_end - cfg.hold_s + step * np.arange(n_windows)
        lo = np.searchsorted(t, starts, side="left")
        hi = np.searchsorted(t, starts + cfg.smooth_s, side="right")
        if np.any(hi <= lo):
            return False
        csum = np.vstack([np.zeros((1, 2)), np.cumsum(xy, axis=0)])
        means = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
        spread = np.hypot(means[:, None, 0] - means[None, :, 0], means[:, None, 1] - means[None, :, 1])
        return bool(spread.max() <= cfg.radius_m)
