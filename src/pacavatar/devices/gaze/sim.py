"""The simulated patient's gaze: fixations, saccades, fixational jitter and drift, blinks.

The patient looks at a target on the display (normalised; in a session the line's point ahead as
projected in the camera image) with the structure of real viewing:

* fixations last a log-normal duration (median ``fixation_median_ms`` 260 ms, most 200-400 ms;
  scene-viewing fixations average about 260-330 ms);
* between fixations a saccade moves the eye to the target (or, with ``explore_prob``, to a random
  point of the display), with the main-sequence duration ``D = 21 ms + 2.2 ms/deg * A``
  (Carpenter 1988) and a smooth velocity profile ``s(u) = u - sin(2 pi u) / (2 pi)`` whose peak,
  ``2 A / D``, is about 450 deg/s for a 10 deg saccade; saccades undershoot slightly (gain 0.95);
* during a fixation the eye drifts (a random walk) and the tracker adds white noise;
* blinks (``blink_rate_hz`` 0.25, i.e. 15 a minute, 100-250 ms each) are invalid samples.

Samples come at ``rate_hz`` (90 Hz, the 4C's rate) on the session clock; ``read()`` returns the
samples due by ``clock.now()``. Deterministic for a seed (a ``numpy.random.Generator``).
``truth`` lists the fixations the patient actually made (start, end, centre), for tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pacavatar.clock import Clock
from pacavatar.devices.gaze.base import GazeSource
from pacavatar.msgs import DisplayGeometry, Fixation, GazeSample

__all__ = ["SimGaze", "SimGazeConfig"]


@dataclass(frozen=True, slots=True)
class SimGazeConfig:
    rate_hz: float = 90.0
    geometry: DisplayGeometry = field(default_factory=DisplayGeometry)
    fixation_median_ms: float = 260.0
    fixation_sigma_log: float = 0.3  # log-normal shape: 5-95 % about 160-420 ms
    fixation_min_ms: float = 100.0
    fixation_max_ms: float = 1200.0
    saccade_intercept_ms: float = 21.0  # main sequence D = intercept + slope * A
    saccade_slope_ms_per_deg: float = 2.2
    saccade_gain: float = 0.95  # saccades undershoot their target a little
    saccade_gain_sd: float = 0.04
    min_saccade_deg: float = 1.0  # closer than this to the target: keep fixating
    explore_prob: float = 0.1  # a saccade goes to a random display point instead of the target
    drift_deg_per_sqrt_s: float = 0.15  # fixational drift, random-walk scale
    noise_deg: float = 0.1  # tracker noise, standard deviation per sample
    blink_rate_hz: float = 0.25
    blink_min_ms: float = 100.0
    blink_max_ms: float = 250.0


class SimGaze(GazeSource):
    """Simulated patient gaze. ``target(t_s)`` gives the point the patient wants to look at
    (normalised display coordinates) or None (then the patient looks around)."""

    name = "gaze.sim"

    def __init__(
        self,
        target: Callable[[float], tuple[float, float] | None],
        clock: Clock,
        config: SimGazeConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.config = config or SimGazeConfig()
        self._target = target
        self._clock = clock
        self._seed = seed
        self._connected = False
        self.truth: list[Fixation] = []
        self._stats = {"samples": 0, "invalid_samples": 0, "saccades": 0, "blinks": 0, "fixations": 0}

    # -- lifecycle -------------------------------------------------------------------------
    def connect(self) -> None:
        cfg = self.config
        self._rng = np.random.default_rng(self._seed)
        g = cfg.geometry
        mm_per_deg = g.viewing_distance_mm * math.tan(math.radians(1.0))
        self._norm_per_deg = np.array([mm_per_deg / g.width_mm, mm_per_deg / g.height_mm])  # near the centre
        self._norm_x, self._norm_y = self._norm_per_deg.tolist()
        self._dt_s = 1.0 / cfg.rate_hz
        self._drift_step_deg = cfg.drift_deg_per_sqrt_s * math.sqrt(self._dt_s)
        self._k = 0  # index of the next sample
        self._t0 = self._clock.now()
        self._eye = np.array([0.5, 0.5])  # where the eye points (normalised)
        self._sacc: tuple[float, float, np.ndarray, np.ndarray] | None = None  # t0, t1, from, to
        self._blink_until = -math.inf
        self._start_fixation(self._t0)
        self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            self._close_fixation(self._t0 + (self._k - 1) * self._dt_s)
        self._connected = False

    def stats(self) -> dict[str, int]:
        return dict(self._stats)

    # -- reading ---------------------------------------------------------------------------
    def read(self) -> list[GazeSample]:
        if not self._connected:
            return []
        now = self._clock.now()
        out: list[GazeSample] = []
        while True:
            t = self._t0 + self._k * self._dt_s
            if t > now + 1e-9:
                break
            out.append(self._sample(t))
            self._k += 1
        return out

    # -- the patient -----------------------------------------------------------------------

    def _start_fixation(self, t: float) -> None:
        cfg = self.config
        dur_ms = cfg.fixation_median_ms * math.exp(cfg.fixation_sigma_log * self._rng.standard_normal())
        dur_ms = min(max(dur_ms, cfg.fixation_min_ms), cfg.fixation_max_ms)
        self._fix_start = t
        self._fix_end = t + dur_ms * 1e-3
        self._fix_sum = [0.0, 0.0]
        self._fix_n = 0
        # a blink during this fixation, with the probability of a Poisson process over it
        if self._rng.random() < 1.0 - math.exp(-cfg.blink_rate_hz * dur_ms * 1e-3):
            b_ms = self._rng.uniform(cfg.blink_min_ms, cfg.blink_max_ms)
            b0 = t + self._rng.uniform(0.0, max(dur_ms - b_ms, 0.0)) * 1e-3
            self._blink_from = b0
            self._blink_until = b0 + b_ms * 1e-3
            self._stats["blinks"] += 1
        else:
            self._blink_from = math.inf

    def _close_fixation(self, t_end: float) -> None:
        if self._fix_n > 0:
            n = self._fix_n
            self.truth.append(Fixation(self._fix_start, t_end, self._fix_sum[0] / n, self._fix_sum[1] / n, n))
            self._stats["fixations"] += 1
            self._fix_n = 0

    def _plan_saccade(self, t: float) -> None:
        """End of a fixation: aim at the target (or explore), or keep fixating when close."""
        cfg = self.config
        target = None if self._rng.random() < cfg.explore_prob else self._target(t)
        goal = np.asarray(self._rng.uniform(0.05, 0.95, size=2) if target is None else target, dtype=np.float64)
        g = cfg.geometry
        amp_deg = float(g.angle_between_deg(self._eye[0], self._eye[1], goal[0], goal[1]))
        if not np.all(np.isfinite(goal)) or amp_deg < cfg.min_saccade_deg:
            self._close_fixation(t - self._dt_s)
            self._start_fixation(t)
            return
        gain = cfg.saccade_gain + cfg.saccade_gain_sd * self._rng.standard_normal()
        end = self._eye + gain * (goal - self._eye)
        dur_s = (cfg.saccade_intercept_ms + cfg.saccade_slope_ms_per_deg * amp_deg) * 1e-3
        self._close_fixation(t - self._dt_s)
        self._sacc = (t, t + dur_s, self._eye.copy(), end)
        self._stats["saccades"] += 1

    def _sample(self, t: float) -> GazeSample:
        """One sample at ``t``. It runs at 90 Hz: the fixation's drift and the noise are worked on
        Python floats, element by element the operations of the 2-vectors they stand for (the same
        bits); the saccades keep their vectors."""
        cfg = self.config
        if self._sacc is None and t >= self._fix_end:
            self._plan_saccade(t)
        if self._sacc is not None:
            s0, s1, p0, p1 = self._sacc
            u = min((t - s0) / (s1 - s0), 1.0)
            prof = u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi)  # smooth main-sequence profile
            self._eye = p0 + prof * (p1 - p0)
            if u >= 1.0:
                self._sacc = None
                self._start_fixation(t + self._dt_s)
        else:
            zx, zy = self._rng.standard_normal(2).tolist()
            ex, ey = self._eye.tolist()
            a = self._drift_step_deg
            ex += a * zx * self._norm_x
            ey += a * zy * self._norm_y
            self._eye = np.array((ex, ey))
            if t >= self._fix_start:
                fs = self._fix_sum
                fs[0] += ex
                fs[1] += ey
                self._fix_n += 1
        zx, zy = self._rng.standard_normal(2).tolist()
        self._stats["samples"] += 1
        if self._blink_from <= t < self._blink_until:
            self._stats["invalid_samples"] += 1
            return GazeSample(t, float("nan"), float("nan"), False)
        ex, ey = self._eye.tolist()
        noise = cfg.noise_deg
        return GazeSample(t, ex + noise * zx * self._norm_x, ey + noise * zy * self._norm_y, True)
