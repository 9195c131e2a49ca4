"""The operator's response time, measured from the calibration's instructed leans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.learn.reaction import ReactionTimeEstimator


def _calibrate(est: ReactionTimeEstimator, delay_s: float, lag_s: float, tremor_m: float = 0.0) -> None:
    """Neutral 2 s, then forward/back/left/right 2.5 s each: a person who starts moving
    ``delay_s`` after each instruction with a first-order posture lag ``lag_s``."""
    phases = [("neutral", 2.0, (0, 0)), ("forward", 2.5, (0, 0.09)), ("back", 2.5, (0, -0.06)),
              ("left", 2.5, (-0.08, 0)), ("right", 2.5, (0.08, 0)), ("drive", 5.0, (0, 0))]  # fmt: skip
    t, pos, dt = 0.0, np.zeros(2), 0.01
    goal_at: list[tuple[float, np.ndarray]] = []
    goal = np.zeros(2)
    for name, dur, target in phases:
        est.phase(t, name, dur)
        goal_at.append((t + delay_s, np.array(target, dtype=float)))
        for _ in range(round(dur / dt)):
            t += dt
            while goal_at and goal_at[0][0] <= t:
                goal = goal_at.pop(0)[1]
            pos += (goal - pos) * (1 - math.exp(-dt / lag_s))
            wob = tremor_m * math.sin(2 * math.pi * 5 * t)
            est.cog(t, pos[0] + wob, pos[1] + wob)


@pytest.mark.parametrize("delay_s, lag_s", [(0.25, 0.25), (0.6, 0.5)])
def test_response_time_is_the_delay_plus_the_posture_half_time(delay_s: float, lag_s: float) -> None:
    est = ReactionTimeEstimator()
    _calibrate(est, delay_s, lag_s, tremor_m=0.012)
    assert len(est.responses_s) == 4
    assert est.reaction_s == pytest.approx(delay_s + math.log(2) * lag_s, abs=0.06)


def test_no_lean_phase_no_estimate() -> None:
    est = ReactionTimeEstimator()
    est.phase(0.0, "neutral", 2.0)
    for k in range(200):
        est.cog(k * 0.01, 0.0, 0.0)
    est.phase(2.0, "drive", 10.0)
    assert math.isnan(est.reaction_s)


def test_samples_a_later_phase_cannot_use_are_dropped_with_the_same_responses() -> None:
    """At each instruction the centres of gravity older than ``base_s`` before it go (no later
    phase looks further back): the responses are those of an estimator that keeps everything."""
    kept, every = ReactionTimeEstimator(), ReactionTimeEstimator()
    every._trim = lambda t_min: None  # type: ignore[method-assign]
    for est in (kept, every):
        _calibrate(est, 0.3, 0.3, tremor_m=0.01)
    assert kept.responses_s == every.responses_s and len(kept.responses_s) == 4
    assert len(kept._t) < 0.2 * len(every._t)
