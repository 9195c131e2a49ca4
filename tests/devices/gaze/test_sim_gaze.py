"""The simulated patient's gaze: rate, determinism, realistic fixations/saccades/blinks."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.gaze.check import check_gaze
from pacavatar.devices.gaze.sim import SimGaze, SimGazeConfig
from pacavatar.msgs import Fixation, GazeSample
from pacavatar.perceive.gaze import DisplayGeometry, angle_between_deg, ivt_fixations


def run(seconds: float, seed: int = 1, config: SimGazeConfig | None = None, target=(0.7, 0.4)):
    clock = SimClock()
    targets = [target] if target is None or isinstance(target[0], float) else target

    def tgt(t):
        return targets[int(t) % len(targets)]

    g = SimGaze(tgt, clock, config, seed=seed)
    g.connect()
    out = []
    for _ in range(int(seconds * 100)):
        clock.advance(0.01)
        out += g.read()
    g.disconnect()
    return g, out


def test_rate_and_time_order():
    _, s = run(2.0)
    assert len(s) == pytest.approx(181, abs=1)  # t = 0 .. 2 s at 90 Hz
    dt = np.diff([x.t_s for x in s])
    assert np.allclose(dt, 1 / 90, atol=1e-9)


def test_deterministic_for_a_seed():
    def key(samples):  # invalid samples carry nan, which never compares equal
        return [(s.t_s, s.valid, s.x if s.valid else None, s.y if s.valid else None) for s in samples]

    a = key(run(3.0, seed=7)[1])
    b = key(run(3.0, seed=7)[1])
    c = key(run(3.0, seed=8)[1])
    assert any(not v for _, v, _, _ in a)  # the comparison covers blinks too
    assert a == b
    assert a != c


def test_fixation_durations_are_realistic():
    g, _ = run(60.0, seed=2, target=[(0.2, 0.3), (0.8, 0.7), (0.5, 0.2)])
    d_ms = np.array([f.duration_s for f in g.truth]) * 1e3
    assert len(d_ms) > 100
    assert 200 <= np.median(d_ms) <= 400
    assert d_ms.min() >= 90


def test_saccades_follow_the_main_sequence():
    quiet = SimGazeConfig(noise_deg=0.0, drift_deg_per_sqrt_s=0.0, blink_rate_hz=0.0, explore_prob=0.0)
    g, s = run(20.0, seed=3, config=quiet, target=[(0.15, 0.5), (0.85, 0.5)])
    geo = DisplayGeometry()
    t = np.array([x.t_s for x in s])
    x = np.array([x.x for x in s])
    y = np.array([x.y for x in s])
    v = angle_between_deg(x[:-1], y[:-1], x[1:], y[1:], geo) / np.diff(t)
    moving = v > 30.0
    # each saccade lasts a few tens of ms: runs of fast samples 2..8 samples long (22-90 ms)
    edges = np.flatnonzero(np.diff(moving.astype(int)))
    runs = np.diff(edges)[::2] if moving[0] == 0 else np.diff(edges)[1::2]
    assert len(runs) >= 8
    assert 2 <= np.median(runs) <= 8
    # a ~35 deg saccade peaks at several hundred deg/s (main sequence), over 11 ms samples
    assert 300 < v.max() < 1200
    assert g.stats()["saccades"] >= 8


def test_looks_at_the_target():
    g, _ = run(30.0, seed=4)
    geo = DisplayGeometry()
    near = [
        f.duration_s
        for f in g.truth
        if angle_between_deg(np.float64(f.x), np.float64(f.y), np.float64(0.7), np.float64(0.4), geo) < 2.0
    ]
    assert sum(near) > 0.7 * sum(f.duration_s for f in g.truth)


def test_blinks_are_invalid_samples():
    g, s = run(60.0, seed=5)
    invalid = [x for x in s if not x.valid]
    assert g.stats()["blinks"] >= 5
    assert len(invalid) == g.stats()["invalid_samples"] > 0
    assert all(math.isnan(x.x) for x in invalid)
    _, s0 = run(20.0, seed=5, config=SimGazeConfig(blink_rate_hz=0.0))
    assert all(x.valid for x in s0)


def test_ivt_recovers_the_simulated_fixations():
    g, s = run(30.0, seed=6, target=[(0.2, 0.3), (0.8, 0.7)])
    found = ivt_fixations(s)
    truth = g.truth
    assert len(found) == pytest.approx(len(truth), rel=0.35)
    # the fixation time found covers most of the true fixation time
    assert sum(f.duration_s for f in found) > 0.7 * sum(f.duration_s for f in truth)


def test_reads_nothing_when_disconnected():
    clock = SimClock()
    g = SimGaze(lambda t: (0.5, 0.5), clock)
    assert g.read() == []


def test_conformance():
    clock = SimClock()
    g = SimGaze(lambda t: (0.3, 0.6), clock, seed=9)
    summary = check_gaze(g, clock.advance, duration_s=2.0)
    assert summary["samples"] >= 170


class _VectorGaze(SimGaze):
    """SimGaze's samples as they were computed on 2-vectors (numpy) before the float shortcut: the
    reference the fast path must equal bit for bit."""

    def _start_fixation(self, t: float) -> None:
        super()._start_fixation(t)
        self._fix_sum = np.zeros(2)  # type: ignore[assignment]

    def _close_fixation(self, t_end: float) -> None:
        if self._fix_n > 0:
            c = self._fix_sum / self._fix_n  # type: ignore[operator]
            self.truth.append(Fixation(self._fix_start, t_end, float(c[0]), float(c[1]), self._fix_n))
            self._stats["fixations"] += 1
            self._fix_n = 0

    def _sample(self, t: float) -> GazeSample:
        cfg = self.config
        if self._sacc is None and t >= self._fix_end:
            self._plan_saccade(t)
        if self._sacc is not None:
            s0, s1, p0, p1 = self._sacc
            u = min((t - s0) / (s1 - s0), 1.0)
            self._eye = p0 + (u - math.sin(2.0 * math.pi * u) / (2.0 * math.pi)) * (p1 - p0)
            if u >= 1.0:
                self._sacc = None
                self._start_fixation(t + self._dt_s)
        else:
            step = cfg.drift_deg_per_sqrt_s * math.sqrt(self._dt_s) * self._rng.standard_normal(2)
            self._eye = self._eye + step * self._norm_per_deg
            if t >= self._fix_start:
                self._fix_sum += self._eye  # type: ignore[arg-type]
                self._fix_n += 1
        noise = cfg.noise_deg * self._rng.standard_normal(2) * self._norm_per_deg
        self._stats["samples"] += 1
        if self._blink_from <= t < self._blink_until:
            self._stats["invalid_samples"] += 1
            return GazeSample(t, float("nan"), float("nan"), False)
        p = self._eye + noise
        return GazeSample(t, float(p[0]), float(p[1]), True)


def test_float_samples_equal_the_vector_computation_bit_for_bit():
    def bits(g: SimGaze) -> tuple:
        clock = SimClock()
        g._clock = clock
        g.connect()
        out = []
        for _ in range(3000):  # 60 s, targets that move, vanish (exploring) and come back
            clock.advance(0.02)
            out += [(s.t_s, struct.pack("dd", s.x, s.y), s.valid) for s in g.read()]
        g.disconnect()
        return out, g.truth, g.stats()

    def tgt(t: float) -> tuple[float, float] | None:
        return None if int(t) % 7 == 0 else (0.3 + 0.05 * (int(t) % 5), 0.6)

    fast = bits(SimGaze(tgt, SimClock(), seed=4))
    ref = bits(_VectorGaze(tgt, SimClock(), seed=4))
    assert fast == ref
    assert fast[2]["blinks"] > 0 and fast[2]["saccades"] > 50 and len(fast[0]) > 5000
