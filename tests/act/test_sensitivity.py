"""Sensitivity control: tremor is removed, intended movement passes without lag, modes switch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.act.sensitivity import (
    PriorSkill,
    SensitivityConfig,
    SensitivityControl,
    equivalent_lowpass_cutoff_hz,
    first_order_lag_s,
)
from pacavatar.msgs import LeanPrediction

DT = 0.02  # 50 Hz control rate
T = np.arange(0.0, 30.0, DT)
SLOW = 0.4 * np.sin(2 * np.pi * 0.1 * T)  # intended slow lean trajectory
TREMOR = 0.1 * np.sin(2 * np.pi * 5.0 * T)  # 5 Hz tremor
STEP = np.where(T >= 5.0, 0.5, 0.0)  # an intended lean change at t = 5 s


def _run(cfg: SensitivityConfig, ny: np.ndarray, nx: np.ndarray | None = None,
         prediction: LeanPrediction | None = None) -> tuple[np.ndarray, SensitivityControl]:  # fmt: skip
    s = SensitivityControl(cfg)
    nx = np.zeros_like(ny) if nx is None else nx
    out = np.array([s.step(float(t), float(a), float(b), prediction).ny for t, a, b in zip(T, nx, ny)])
    return out, s


def _band_power(sig: np.ndarray, lo_hz: float = 4.0, hi_hz: float = 6.0) -> float:
    f = np.fft.rfftfreq(sig.size, DT)
    p = np.abs(np.fft.rfft(sig)) ** 2
    return float(p[(f > lo_hz) & (f < hi_hz)].sum())


def _delay_s(y: np.ndarray, level: float) -> float:
    k0 = int(np.argmax(T >= 5.0))
    return float(np.argmax(y[k0:] >= level)) * DT


def test_off_is_identity() -> None:
    s = SensitivityControl(SensitivityConfig(mode="off"))
    rng = np.random.default_rng(0)
    for t, (a, b) in zip(T[:200], rng.uniform(-1, 1, (200, 2))):
        out = s.step(float(t), float(a), float(b), LeanPrediction(0.3, 0.3, 0.9))
        assert (out.nx, out.ny, out.gain, out.dead_zone, out.smoothing) == (a, b, 1.0, 0.0, 0.0)


def test_on_removes_most_tremor_power() -> None:
    y, _ = _run(SensitivityConfig(mode="on"), SLOW + TREMOR)
    kept = _band_power(y[250:]) / _band_power((SLOW + TREMOR)[250:])
    assert kept < 0.1
    # and the slow intended trajectory is still followed
    assert np.max(np.abs(y[250:] - SLOW[250:])) < 0.1


def test_on_passes_an_intended_step_with_little_delay() -> None:
    y_clean, _ = _run(SensitivityConfig(mode="on"), STEP)
    y_trem, _ = _run(SensitivityConfig(mode="on"), STEP + TREMOR)
    assert _delay_s(y_clean, 0.45) <= 0.06  # 90 % within three control periods
    assert _delay_s(y_trem, 0.25) <= 0.04


def test_lowpass_with_the_same_mean_lag_is_slower_on_a_step_and_no_better_on_tremor() -> None:
    on_y, on = _run(SensitivityConfig(mode="on"), SLOW + TREMOR)
    fc = equivalent_lowpass_cutoff_hz(on.mean_added_lag_s, DT)
    lp_cfg = SensitivityConfig(mode="lowpass", lowpass_cutoff_hz=fc)
    lp_y, lp = _run(lp_cfg, SLOW + TREMOR)
    assert lp.mean_added_lag_s == pytest.approx(on.mean_added_lag_s, rel=1e-6)
    x = (SLOW + TREMOR)[250:]
    assert _band_power(lp_y[250:]) / _band_power(x) > 0.5 * _band_power(on_y[250:]) / _band_power(x)
    step_lp, _ = _run(lp_cfg, STEP)
    step_on, _ = _run(SensitivityConfig(mode="on"), STEP)
    assert _delay_s(step_lp, 0.45) > 3 * _delay_s(step_on, 0.45)


def test_equivalent_cutoff_inverts_the_first_order_lag() -> None:
    for fc in (0.3, 1.0, 4.0, 12.0):
        lag = first_order_lag_s(fc, DT)
        assert equivalent_lowpass_cutoff_hz(lag, DT) == pytest.approx(fc, rel=1e-9)
    assert first_order_lag_s(1.0, DT) == pytest.approx(1 / (2 * math.pi), rel=0.1)
    assert equivalent_lowpass_cutoff_hz(0.0) == math.inf


def test_confident_agreeing_calm_lean_passes_unfiltered() -> None:
    pred = LeanPrediction(0.0, 0.4, 0.95)
    lean = 0.4 + 0.05 * np.sin(2 * np.pi * 0.5 * T)  # slow sway near the usual lean, no tremor
    with_pred, s = _run(SensitivityConfig(mode="on"), lean, prediction=pred)
    without, _ = _run(SensitivityConfig(mode="on"), lean)
    err_with = np.max(np.abs(with_pred[50:] - lean[50:]))
    err_without = np.max(np.abs(without[50:] - lean[50:]))
    assert err_with < 0.005
    assert err_without > 3 * err_with


def test_tremor_at_a_confident_place_widens_the_dead_zone_at_full_gain() -> None:
    """The gate holds the output at the usual lean; it never lowers the gain (driving slower
    would lower the deviation by itself)."""
    pred = LeanPrediction(0.0, 0.4, 0.95)
    s = SensitivityControl(SensitivityConfig(mode="on", dead_zone_per_rms=1.5))
    outs = [s.step(float(t), 0.0, float(0.4 + v), pred) for t, v in zip(T[:500], TREMOR[:500])]
    last = outs[-1]
    assert last.dead_zone > 0.05
    assert all(o.gain == 1.0 for o in outs)
    assert last.smoothing > 0.5
    # the output sits at the prediction: the tremor is inside the dead zone
    assert max(abs(o.ny - 0.4) for o in outs[-100:]) < 0.01
    # the same tremor without a prediction: no dead zone, full gain
    s2 = SensitivityControl(SensitivityConfig(mode="on", dead_zone_per_rms=1.5))
    o2 = [s2.step(float(t), 0.0, float(0.4 + v), None) for t, v in zip(T[:500], TREMOR[:500])][-1]
    assert o2.dead_zone == 0.0 and o2.gain == 1.0


def test_lowpass_is_a_first_order_filter() -> None:
    cfg = SensitivityConfig(mode="lowpass", lowpass_cutoff_hz=2.0)
    y, _ = _run(cfg, STEP)
    k0 = int(np.argmax(T >= 5.0))
    a = 1 - math.exp(-2 * math.pi * 2.0 * DT)
    n = np.arange(20) + 1
    np.testing.assert_allclose(y[k0 : k0 + 20], 0.5 * (1 - (1 - a) ** n), rtol=1e-12)


def test_repeated_timestamps_and_bad_config() -> None:
    s = SensitivityControl(SensitivityConfig(mode="on"))
    s.step(1.0, 0.0, 0.0)
    out = s.step(1.0, 0.0, 0.5)  # clock did not advance: nominal dt, still finite
    assert math.isfinite(out.ny)
    with pytest.raises(ValueError):
        SensitivityConfig(mode="fast")  # type: ignore[arg-type]
    assert SensitivityControl(SensitivityConfig(mode="lowpass")).mode == "lowpass"


_FILTER = dict(mode="on", use_prediction=False, anticipation=False, gaze_attention=False)


def test_filter_mode_ignores_every_prediction() -> None:
    """The experiment's ``filter``: the adaptive tremor filter, the same with or without any
    prediction, and it still removes the tremor."""
    lean = SLOW + TREMOR
    pred = LeanPrediction(0.3, -0.2, 0.95, ahead_nx=-0.5, ahead_ny=0.5, ahead_confidence=0.9,
                          target_nx=0.5, target_ny=0.5, target_confidence=0.9, reaction_s=0.8)  # fmt: skip
    with_pred, _ = _run(SensitivityConfig(**_FILTER), lean, prediction=pred)
    without, _ = _run(SensitivityConfig(**_FILTER), lean)
    np.testing.assert_array_equal(with_pred, without)
    assert _band_power(with_pred) < 0.1 * _band_power(lean)


def _anticipated(cfg: SensitivityConfig, lean_ny: float, pred: LeanPrediction) -> float:
    s = SensitivityControl(cfg)
    out = None
    for t in T[:200]:
        out = s.step(float(t), 0.0, lean_ny, pred)
    assert out is not None
    return out.ny


def test_anticipation_adds_the_lean_change_expected_ahead() -> None:
    here = dict(nx=0.0, ny=0.4, confidence=0.9)
    pred = LeanPrediction(**here, ahead_nx=0.0, ahead_ny=0.6, ahead_confidence=0.9, reaction_s=0.8)
    on = _anticipated(SensitivityConfig(mode="on"), 0.4, pred)
    off = _anticipated(SensitivityConfig(mode="on", anticipation=False), 0.4, pred)
    assert off == pytest.approx(0.4, abs=1e-6)
    assert on == pytest.approx(0.4 + 0.9 * 0.9 * 0.2, abs=0.01)  # both confidences x the change
    # with gaze attention the change toward the attentional point is used instead
    tgt = LeanPrediction(**here, ahead_nx=0.0, ahead_ny=0.6, ahead_confidence=0.9,
                         target_nx=0.0, target_ny=0.2, target_confidence=0.9, reaction_s=0.8)  # fmt: skip
    assert _anticipated(SensitivityConfig(mode="on"), 0.4, tgt) < 0.4
    assert _anticipated(SensitivityConfig(mode="on", gaze_attention=False), 0.4, tgt) > 0.4


def test_anticipation_never_overrides_a_deliberate_lean() -> None:
    # the operator leans back deliberately (a step to -0.5) where the habit is forward and the
    # association expects even more forward ahead: the command follows the operator
    pred = LeanPrediction(0.0, 0.4, 0.9, ahead_nx=0.0, ahead_ny=0.7, ahead_confidence=0.9, reaction_s=0.8)
    s = SensitivityControl(SensitivityConfig(mode="on"))
    outs = [s.step(float(t), 0.0, -0.5 if t >= 2.0 else 0.4, pred).ny for t in T[:250]]
    after = np.array(outs[105:])
    assert np.all(after <= 0.0)  # never pushed across zero against the lean
    assert after[-1] == pytest.approx(-0.5, abs=0.01)  # far from the habit: no anticipation
    # and a large anticipated change is bounded
    big = LeanPrediction(0.0, 0.0, 0.99, ahead_nx=0.0, ahead_ny=1.0, ahead_confidence=0.99)
    assert _anticipated(SensitivityConfig(mode="on", max_anticipation=0.1), 0.0, big) <= 0.1 + 1e-9


def test_a_lean_change_toward_the_habit_of_the_place_opens_the_filter_under_tremor() -> None:
    """The gate: a small sustained change toward the lean usually made here is intended (the
    operator turns into a known curve), the same change away from it is filtered as before."""
    k0 = int(np.argmax(T >= 5.0))

    def settle_time(target: float, pred: LeanPrediction | None) -> float:
        lean = np.where(T >= 5.0, target, 0.0) + TREMOR
        y, _ = _run(SensitivityConfig(mode="on", anticipation=False), lean, prediction=pred)
        return float(np.argmax(np.abs(y[k0:]) >= 0.8 * abs(target))) * DT

    habit = LeanPrediction(0.0, 0.15, 0.9)
    toward = settle_time(0.15, habit)
    plain = settle_time(0.15, None)
    away = settle_time(-0.15, habit)
    assert toward < 0.5 * plain
    assert away > 1.5 * toward  # away from the habit the gate does not open the filter


def test_a_model_from_earlier_sessions_feeds_its_turn_ahead_forward() -> None:
    """(b) with a prior (the model as the session started): the turn lean earlier sessions made at
    the place ahead is added to the turn axis, in proportion to its confidence, the forward lean
    is the operator's; off without the switch; the attentional point's place replaces the place
    ahead with gaze attention."""
    prior = dict(prior_ahead_nx=-0.2, prior_ahead_ny=0.5, prior_ahead_confidence=0.8)
    pred = LeanPrediction(0.0, 0.4, 0.9, **prior)
    w = SensitivityConfig().prior_feedforward * 0.8 * math.exp(-(0.2**2 + 0.1**2) / (2 * 0.25**2))
    on = SensitivityControl(SensitivityConfig(mode="on"))
    off = SensitivityControl(SensitivityConfig(mode="on", anticipation=False))
    for t in T[:200]:
        a = on.step(float(t), 0.0, 0.4, pred)
        b = off.step(float(t), 0.0, 0.4, pred)
    assert (b.nx, b.ny) == pytest.approx((0.0, 0.4), abs=1e-6)
    assert a.nx == pytest.approx(-0.2 * w, abs=0.01)
    assert a.ny == pytest.approx(0.4, abs=1e-6)
    # a first session (no prior): the change ahead - here of the live association, as before
    first = LeanPrediction(0.0, 0.4, 0.9, ahead_nx=0.0, ahead_ny=0.6, ahead_confidence=0.9)
    assert _anticipated(SensitivityConfig(mode="on"), 0.4, first) == pytest.approx(0.4 + 0.81 * 0.2, abs=0.01)
    # gaze: the prior on the way to the attentional point, not straight ahead
    both = LeanPrediction(0.0, 0.4, 0.9, **prior, target_confidence=0.9,
                          prior_target_nx=0.2, prior_target_ny=0.4, prior_target_confidence=0.8)  # fmt: skip
    assert _anticipated_nx(SensitivityConfig(mode="on"), 0.4, both) > 0.05
    assert _anticipated_nx(SensitivityConfig(mode="on", gaze_attention=False), 0.4, both) < -0.05


def test_the_control_reports_the_turn_lean_it_fed_forward() -> None:
    """``fed_forward_nx``: what (b) added to the turn axis at the last step (the cognition node keeps it
    with each sample, ``prior_effective``): the output with the switch minus the output without it."""
    rng = np.random.default_rng(3)
    on = SensitivityControl(SensitivityConfig(mode="on"))
    off = SensitivityControl(SensitivityConfig(mode="on", anticipation=False))
    fed = []
    for k, t in enumerate(T[:300]):
        lean = -0.05 + 0.02 * math.sin(0.2 * k) + 0.01 * float(rng.standard_normal())
        pred = LeanPrediction(0.0, 0.4, 0.9, prior_ahead_nx=-0.1 if k < 150 else 0.0, prior_ahead_ny=0.4,
                              prior_ahead_confidence=0.6)  # fmt: skip
        a, b = on.step(float(t), lean, 0.4, pred), off.step(float(t), lean, 0.4, pred)
        assert on.fed_forward_nx == pytest.approx(a.nx - b.nx, abs=1e-12)
        assert off.fed_forward_nx == 0.0
        fed.append(on.fed_forward_nx)
    assert min(fed[1:150]) < -0.02 and max(np.abs(fed[150:])) < 1e-12  # toward the prior; none without one


def _anticipated_nx(cfg: SensitivityConfig, lean_ny: float, pred: LeanPrediction) -> float:
    s = SensitivityControl(cfg)
    out = None
    for t in T[:200]:
        out = s.step(float(t), 0.0, lean_ny, pred)
    assert out is not None
    return out.nx


def test_the_prior_never_overrides_a_deliberate_lean_against_it() -> None:
    # the model says "turn left here" (nx -0.6); the operator turns right deliberately (+0.2):
    # the turn axis follows the operator (no blend toward the left, never across zero)
    # (also with the closeness gate wide open, so that only the deliberate-lean rules hold it)
    pred = LeanPrediction(0.0, 0.3, 0.9, prior_ahead_nx=-0.6, prior_ahead_ny=0.3, prior_ahead_confidence=0.9)
    for sigma in (0.25, 10.0):
        s = SensitivityControl(SensitivityConfig(mode="on", anticipation_sigma=sigma, max_anticipation=1.0))
        outs = [s.step(float(t), 0.2 if t >= 2.0 else -0.6, 0.3, pred).nx for t in T[:250]]
        after = np.array(outs[105:])
        assert np.all(after >= 0.0)
        if sigma == 0.25:  # far from the habit: the operator's lean as it is
            assert after[-1] == pytest.approx(0.2, abs=0.02)


def test_prior_skill_scores_each_prediction_when_it_is_due() -> None:
    sk = PriorSkill()
    assert math.isnan(sk.gain) and sk.reliability == 1.0  # nothing scored yet: the feedforward as it was
    sk.observe(0.0, 0.0)
    sk.predict(1.0, 0.5)  # due at 1 s
    sk.observe(0.5, 0.2)  # not due yet: only joins the mean (0.1)
    assert sk.n_scored == 0
    sk.observe(1.0, 0.4)  # due: the operator leans 0.4 where 0.5 was predicted
    assert sk.n_scored == 1
    assert sk.gain == pytest.approx(0.4 / 0.5) and sk.reliability == pytest.approx(0.8)
    assert sk.skill == pytest.approx(1.0 - 0.1**2 / 0.3**2)  # against the mean so far (0.1)
    sk.predict(2.0, -0.5)
    sk.predict(2.0, -0.5)
    sk.observe(2.0, 0.4)  # predictions of the wrong sign outweigh the right one
    assert sk.gain < 0.0 and sk.reliability == 0.0


def _turns_with_prior(cfg: SensitivityConfig, sign: float, tau: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """The operator's turn lean follows curves (0.3 sin, 0.1 Hz); the prior predicts, for each moment,
    ``sign`` x the lean at that moment + tau (1: a good prior, -1: a wrong one). Returns the lean and the output."""
    lean = 0.3 * np.sin(2 * np.pi * 0.1 * T)
    ahead = sign * 0.3 * np.sin(2 * np.pi * 0.1 * (T + tau))
    s = SensitivityControl(cfg)
    out = []
    for t, x, a in zip(T, lean, ahead):
        p = LeanPrediction(float(x), 0.3, 0.9, reaction_s=tau, prior_ahead_nx=float(a), prior_ahead_ny=0.3,
                           prior_ahead_confidence=0.9)  # fmt: skip
        out.append(s.step(float(t), float(x), 0.3, p).nx)
    return lean, np.array(out)


def test_the_feedforward_fades_where_the_prior_predicts_this_session_badly_and_stays_where_it_predicts_well() -> None:
    """(b) with ``prior_skill``: a prior that predicts the operator's turn lean after the response
    time keeps its feedforward; one that predicts the opposite is faded out after a few seconds
    (without the skill it keeps pushing the wrong way)."""
    cfg = SensitivityConfig(
        mode="on", use_prediction=False, gaze_attention=False, anticipation_sigma=10.0, prior_skill=True
    )
    late = T >= 10.0
    lean, plain = _turns_with_prior(SensitivityConfig(**{**cfg.__dict__, "anticipation": False}), 1.0)
    _, good = _turns_with_prior(cfg, 1.0)
    ff_good = good - plain
    _, bad = _turns_with_prior(cfg, -1.0)
    ff_bad = bad - plain
    _, bad_unscaled = _turns_with_prior(SensitivityConfig(**{**cfg.__dict__, "prior_skill": False}), -1.0)
    # the good prior: a feedforward of about prior_feedforward x confidence x the lean ahead, same sign as the turn
    assert np.mean(np.abs(ff_good[late])) > 0.1
    assert np.corrcoef(ff_good[late], lean[late])[0, 1] > 0.8
    # the wrong prior: faded to nothing, where without the skill it keeps a large feedforward
    assert np.max(np.abs(ff_bad[late])) < 0.02
    assert np.mean(np.abs((bad_unscaled - plain)[late])) > 0.05
