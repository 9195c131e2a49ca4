"""The operator's response time, measured from the session's own data (the calibration).

The calibration shows the operator four instructions at known times (lean forward, back, left,
right; the ``operator.phase`` events). Each is a step stimulus, and the centre of gravity's
response to it is a step response: nothing for the reaction time, then the posture moving toward
the new lean. For each lean phase starting at ``t0`` the estimator takes the posture before
(mean centre of gravity over ``base_s`` before ``t0``) and the posture reached (mean over the
last ``reach_s`` of the phase), and finds when the centre of gravity, projected on that
excursion and smoothed over ``smooth_s``, first covers half of it. The **response time** is the
median over the phases of that time minus ``t0``: the operator's reaction time plus the part of
their posture lag that delays a lean in the loop (for a first-order posture lag ``T``, ``ln 2 T``).
It is what the operator adds to the loop between what the display shows and the lean, so it is
the horizon of the anticipation (``act/sensitivity.py``). No parameter of the operator is read;
phases with an excursion under ``min_excursion_m`` are skipped, and until one phase was measured
``reaction_s`` is NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ReactionConfig", "ReactionTimeEstimator"]

LEAN_PHASES = ("forward", "back", "left", "right")


@dataclass(frozen=True)
class ReactionConfig:
    base_s: float = 0.3  # posture before the instruction: mean over this long before it
    reach_s: float = 0.6  # posture reached: mean over the end of the phase
    smooth_s: float = 0.1  # moving average of the centre of gravity (tremor, sway)
    min_excursion_m: float = 0.01
    max_response_s: float = 2.0

    def __post_init__(self) -> None:
        if min(self.base_s, self.reach_s, self.smooth_s, self.min_excursion_m, self.max_response_s) <= 0:
            raise ValueError("every ReactionConfig field must be positive")


class ReactionTimeEstimator:
    """``phase(t_s, name)`` at each instruction, ``cog(t_s, x_m, y_m)`` for every centre of
    gravity; ``reaction_s`` is the median response time of the lean phases measured so far."""

    def __init__(self, config: ReactionConfig | None = None) -> None:
        self.config = config if config is not None else ReactionConfig()
        self._t: list[float] = []
        # the positions as two lists of floats (no tuple per 100 Hz sample for the garbage collector to track)
        self._x: list[float] = []
        self._y: list[float] = []
        self._phases: list[tuple[float, str, float]] = []
        self.responses_s: list[float] = []
        self.reaction_s = math.nan

    def phase(self, t_s: float, name: str, duration_s: float = math.inf) -> None:
        """An instruction shown at ``t_s`` for ``duration_s`` (the phase ends at the next one)."""
        if self._phases and self._phases[-1][1] in LEAN_PHASES:
            t0, _, dur = self._phases[-1]
            self._measure(t0, min(t_s, t0 + dur))
        self._phases.append((t_s, name, duration_s))
        if name not in LEAN_PHASES and not any(p[1] in LEAN_PHASES for p in self._phases[:-1]):
            # before the first lean phase only the last base_s matter
            self._trim(t_s - 2 * self.config.base_s)
        elif self._t and self._t[-1] <= t_s:
            # a later phase looks back base_s before its start at most: older samples are done with
            # (not when the clock went back past them)
            self._trim(t_s - self.config.base_s)

    def cog(self, t_s: float, x_m: float, y_m: float) -> None:
        if not self._phases or self._phases[-1][1] == "drive":
            return  # only the calibration is measured
        if math.isfinite(x_m) and math.isfinite(y_m):
            self._t.append(t_s)
            self._x.append(x_m)
            self._y.append(y_m)

    def _trim(self, t_min: float) -> None:
        k = 0
        while k < len(self._t) and self._t[k] < t_min:
            k += 1
        del self._t[:k]
        del self._x[:k]
        del self._y[:k]

    def _measure(self, t0: float, t1: float) -> None:
        c = self.config
        t = np.asarray(self._t)
        xy = np.column_stack((np.asarray(self._x, dtype=np.float64), np.asarray(self._y, dtype=np.float64)))
        before = (t >= t0 - c.base_s) & (t < t0)
        reached = (t >= t1 - c.reach_s) & (t < t1)
        during = (t >= t0) & (t < t1)
        if before.sum() < 3 or reached.sum() < 3 or during.sum() < 10:
            return
        base = xy[before].mean(axis=0)
        e = xy[reached].mean(axis=0) - base
        amp = float(np.hypot(*e))
        if amp < c.min_excursion_m:
            return
        prog = (xy[during] - base) @ e / (amp * amp)
        td = t[during]
        dt = float(np.median(np.diff(td))) if td.size > 1 else 0.01
        w = max(1, round(c.smooth_s / dt))
        smooth = np.convolve(prog, np.ones(w) / w, mode="full")[: prog.size]  # causal average
        k = np.flatnonzero(smooth >= 0.5)
        if k.size:
            r = float(td[k[0]] - t0) - 0.5 * (w - 1) * dt  # the causal average's own delay
            if 0.0 <= r <= c.max_response_s:
                self.responses_s.append(r)
                self.reaction_s = float(np.median(self.responses_s))
