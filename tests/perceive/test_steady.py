"""The steady-hold detector of the adaptive calibration (perceive/steady.py), on synthetic CoGs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.config import ConfigError, SystemConfig, from_dict
from pacavatar.perceive.steady import LEAN_DIRECTIONS, SteadyHold, SteadyHoldConfig

RATE_HZ = 100.0


def feed(hold: SteadyHold, xy_of_t, t0: float, t1: float, valid_of_t=lambda t: True) -> float | None:
    """Feed samples at 100 Hz from t0 to t1; the time the hold was detected, or None."""
    for k in range(int(round((t1 - t0) * RATE_HZ))):
        t = t0 + k / RATE_HZ
        x, y = xy_of_t(t)
        if hold.add(t, x, y, valid_of_t(t)):
            return t
    return None


def tremor(t: float, amp_m: float = 0.014, f_hz: float = 5.3) -> tuple[float, float]:
    s = amp_m * math.sin(2 * math.pi * f_hz * t)
    return 0.01 + 0.7 * s, 0.03 + 0.7 * s  # a tremor along a diagonal, around (1, 3) cm


def test_a_still_posture_is_held_after_hold_s_even_with_a_tremor() -> None:
    h = SteadyHold(SteadyHoldConfig(hold_s=1.5))
    h.reset()
    t = feed(h, tremor, 0.0, 5.0)
    assert t is not None and 1.5 <= t < 1.6  # as soon as the hold is covered
    assert h.window().shape[1] == 2 and len(h.window()) >= 150
    assert np.allclose(h.window().mean(axis=0), (0.01, 0.03), atol=0.003)


def test_a_moving_lean_is_not_steady_until_it_stops() -> None:
    h = SteadyHold(SteadyHoldConfig(hold_s=1.5))
    h.reset(LEAN_DIRECTIONS["forward"], (0.0, 0.0))

    def lean(t: float) -> tuple[float, float]:  # forward at 4 cm/s for 2 s, then held at 8 cm
        return 0.0, 0.04 * min(t, 2.0)

    t = feed(h, lean, 0.0, 6.0)
    assert t is not None and 3.0 < t < 3.6  # within a hold (plus a window) of the stop at 2 s


def test_a_lean_phase_needs_the_lean_in_its_direction() -> None:
    cfg = SteadyHoldConfig(hold_s=1.0, min_lean_m=0.015)
    h = SteadyHold(cfg)
    h.reset(LEAN_DIRECTIONS["forward"], (0.0, 0.03))
    assert feed(h, lambda t: (0.0, 0.03), 0.0, 4.0) is None  # still at neutral: not yet leant
    h.reset(LEAN_DIRECTIONS["forward"], (0.0, 0.03))
    assert feed(h, lambda t: (0.0, 0.0), 0.0, 4.0) is None  # leant back in the forward phase
    h.reset(LEAN_DIRECTIONS["left"], (0.0, 0.03))
    assert feed(h, lambda t: (-0.02, 0.03), 0.0, 4.0) is not None  # 2 cm to the left
    h.reset(LEAN_DIRECTIONS["right"], (0.0, 0.03))
    assert feed(h, lambda t: (-0.02, 0.03), 0.0, 4.0) is None


def test_progress_grows_with_the_steady_hold_and_falls_back_when_it_breaks() -> None:
    h = SteadyHold(SteadyHoldConfig(hold_s=1.5))
    h.reset(LEAN_DIRECTIONS["forward"], (0.0, 0.0))
    assert h.progress() == 0.0
    feed(h, lambda t: (0.0, 0.04 * t), 0.0, 2.0)  # still leaning (moving): no hold yet
    assert h.progress() < 0.4
    feed(h, lambda t: (0.0, 0.08), 2.0, 2.75)  # held at 8 cm for 0.75 s: about half the hold
    assert 0.3 <= h.progress() <= 0.7
    assert feed(h, lambda t: (0.0, 0.08), 2.75, 5.0) is not None and h.progress() == 1.0
    h.reset(LEAN_DIRECTIONS["forward"], (0.0, 0.0))
    feed(h, lambda t: (0.0, 0.0), 0.0, 1.4)  # steady, but at neutral in a lean phase: nothing
    assert h.progress() == 0.0


def test_a_slow_drift_is_not_a_hold() -> None:
    h = SteadyHold(SteadyHoldConfig(hold_s=1.5, radius_m=0.01))
    h.reset()
    assert feed(h, lambda t: (0.03 * t, 0.0), 0.0, 6.0) is None  # 3 cm/s: the windows' means spread


def test_an_invalid_sample_or_a_gap_starts_the_hold_again() -> None:
    h = SteadyHold(SteadyHoldConfig(hold_s=1.5))
    h.reset()
    t = feed(h, lambda t: (0.0, 0.0), 0.0, 5.0, valid_of_t=lambda t: not 1.0 <= t < 1.05)
    assert t is not None and 2.55 <= t < 2.7 and h.restarts == 1
    h.reset()
    for k in range(100):
        assert not h.add(k / 100, 0.0, 0.0)
    assert not h.add(1.6, 0.0, 0.0)  # 0.61 s without a sample: a new hold from here
    assert h.restarts == 2 and len(h.window()) == 1


def test_config_is_checked_and_named_in_the_system_config() -> None:
    with pytest.raises(ValueError, match="smooth_s"):
        SteadyHoldConfig(hold_s=0.4, smooth_s=0.5)
    with pytest.raises(ValueError, match="radius_m"):
        SteadyHoldConfig(radius_m=float("nan"))
    with pytest.raises(ConfigError, match="steady.*hold_s"):
        from_dict(SystemConfig, {"steady": {"hold_s": -1.0}})
    assert from_dict(SystemConfig, {"steady": {"hold_s": 2.0}}).steady.hold_s == 2.0
