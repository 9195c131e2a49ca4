"""The platform's fused per-step kernel (``platform._cycle``) against the same step taken from the
separate parts it fuses: the encodings, the read-out of the association and of the action
population's activity trace, ``SpikeResponseNetwork.step`` and the trace's fold; and the read-out
against a plain numpy transcription of its equations (``learn/platform.py``'s docstring, item 4)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pacavatar.learn.platform import CognitionConfig, CognitivePlatform, LeanPrediction


def _trained(seed: int = 3, steps: int = 400) -> CognitivePlatform:
    cog = CognitivePlatform(CognitionConfig(), seed=seed)
    rng = np.random.default_rng(seed)
    cog.observe_free_space(rng.uniform(-3.0, 3.0, (400, 2)))
    for k in range(steps):
        t = 0.02 * k
        xy = np.array([2.0 * np.cos(0.3 * t), 2.0 * np.sin(0.3 * t)])
        lean = np.array([np.sin(0.3 * t), 0.5]) + rng.normal(0.0, 0.02, 2)
        cog.observe_action(lean)
        cog.step(t, xy, lean, attention_xy_m=xy + 0.5 if k % 7 == 0 else None)
    return cog


def _copy(cog: CognitivePlatform) -> CognitivePlatform:
    meta, arrays = cog.state_dict()
    return CognitivePlatform.from_state(meta, arrays, cog.config)


def _numpy_readout(cog: CognitivePlatform, p_rows: np.ndarray, p_act: np.ndarray, activity: bool = True) -> tuple:
    """Item 4 of the platform's docstring in numpy: u_i = sum_j a_j w_ji / sum_j a_j, v_i = u_i /
    w_max + activity_weight z_i, the lean = sum_i v_i r_i / sum_i v_i, the confidence from the
    mass and the spread of u. (nx, ny, confidence), or None when there is nothing to read."""
    c = cog.config
    if p_rows.size == 0 or p_act.sum() <= 0.0:
        return None
    post = cog._act.neuron_index
    r = cog._act.nodes
    W = cog.snn.weights_view
    u = p_act @ W[np.ix_(cog._perc.neuron_index[p_rows], post)] / p_act.sum()
    mass = u.sum()
    if mass <= 0.0:
        return None
    v = u / c.hebbian.w_max + (c.activity_weight if activity else 0.0) * cog._z[post]
    nx, ny = v @ r / v.sum()
    mean = u @ r / mass
    spread2 = (u * ((r - mean) ** 2).sum(axis=1)).sum() / mass
    m = mass / c.hebbian.w_max
    return nx, ny, m / (m + c.mass_half) / (1.0 + spread2 / c.lean_sigma**2)


def _close(p: LeanPrediction, want: tuple | None) -> bool:
    if want is None:
        return p.confidence == 0.0
    return bool(np.allclose((p.nx, p.ny, p.confidence), want, rtol=0.0, atol=1e-12))


def _by_parts(cog: CognitivePlatform, t: float, xy: np.ndarray, lean: np.ndarray | None, att: np.ndarray | None):
    """Steps 3-5 as separate calls (the platform's code before the fused kernel), with the
    activity trace z as the prediction reads it: aligned (forgotten after a gap) before the
    read-out, folded with the step's PSP traces after the SNN step."""
    c, snn = cog.config, cog.snn
    perc, act = cog._perc, cog._act
    p_rows, p_act = perc.encode(xy, c.place_k, c.place_sigma_m)
    a_rows, a_act = act.encode(lean, c.lean_k, c.lean_sigma)
    h_ext = np.zeros(snn.n_neurons)
    if att is not None:
        g_rows, g_act = perc.encode(att, c.place_k, c.place_sigma_m)
        h_ext[perc.neuron_index[g_rows]] = c.attention_gain * g_act
    h_ext[perc.neuron_index[p_rows]] += c.place_gain * p_act
    h_ext[act.neuron_index[a_rows]] = c.lean_gain * a_act
    if cog._z_t is not None and not 0.0 <= t - cog._z_t <= c.activity_gap_s:
        cog._z, cog._z_t = np.zeros_like(cog._z), None  # the neurons do not change here (asserted)
    prediction = cog._predict(p_rows, p_act)
    reference = _numpy_readout(cog, p_rows, p_act)
    snn.learning = lean is not None
    spikes = snn.step(h_ext)
    dt = t - cog._z_t if cog._z_t is not None and t > cog._z_t else 0.02
    cog._z += (1.0 - math.exp(-dt / c.activity_tau_s)) * (snn.psp - cog._z)
    cog._z_t = t
    return prediction, reference, spikes, perc.node_ids[p_rows], act.node_ids[a_rows]


def test_the_fused_step_is_the_step_by_parts_bit_for_bit() -> None:
    base = _trained()
    rng = np.random.default_rng(1)
    fused, parts = _copy(base), _copy(base)
    fused.flush()
    parts.flush()
    ids = fused.snn.ids
    assert np.array_equal(fused._z_ids, ids) and np.array_equal(parts._z_ids, ids)
    c = parts.config
    used_activity = 0
    for k in range(240):
        t = 10.0 + 0.02 * k + (2.0 if k >= 120 else 0.0)  # a gap at k = 120: the trace is forgotten
        xy = rng.uniform(-2.5, 2.5, 2)
        lean = None if k % 11 == 0 else rng.uniform(-0.6, 0.6, 2)
        att = xy + 0.4 if k % 3 == 0 else None
        # (nothing buffered: neither copy's GNGs move, so only steps 3-5 differ in how they run)
        assert fused._act.n_buffered == parts._act.n_buffered == 0
        rows = parts._perc.encode(xy + 0.3, c.place_k, c.place_sigma_m)
        for activity in (True, False):
            ahead = fused.predict(xy + 0.3, activity=activity)
            assert ahead == parts._predict(*rows, activity=activity)
            assert _close(ahead, _numpy_readout(parts, *rows, activity=activity))
        st = fused.step(t, xy, lean, att)
        prediction, reference, spikes, active_p, active_a = _by_parts(parts, t, xy, lean, att)
        assert st.prediction == prediction
        assert _close(st.prediction, reference)
        used_activity += st.prediction != parts._predict(*parts._perc.encode(xy, c.place_k, c.place_sigma_m), False)
        assert np.array_equal(st.spikes, spikes)
        assert np.array_equal(st.active_perceptual, active_p) and np.array_equal(st.active_action, active_a)
        assert np.array_equal(fused._z, parts._z) and fused._z_t == parts._z_t
    assert used_activity > 100  # the activity trace moved the read-out (not a place-only comparison)
    assert any(dataclasses.astuple(fused.predict(p))[2] > 0 for p in rng.uniform(-2, 2, (20, 2)))
    assert np.array_equal(fused.snn.weights, parts.snn.weights)
    assert np.array_equal(fused.snn.h, parts.snn.h) and np.array_equal(fused.snn.psp, parts.snn.psp)
    assert not np.array_equal(fused.snn.weights, base.snn.weights)  # it learnt on the way
    assert np.array_equal(fused.snn.ids, ids)


def test_the_fused_prediction_holds_out_this_steps_lean() -> None:
    """Causal: the prediction of a step is read from the weights and the activity trace before
    that step's Hebbian update and fold, so the lean given at the step cannot change it; it does
    change what the next step reads."""
    base = _trained(seed=4)
    base.flush()
    xy = np.array([1.5, 1.0])
    one, other = np.array([-0.8, -0.6]), np.array([0.8, 0.6])
    a, b = _copy(base), _copy(base)
    for k in range(15):
        t = 8.0 + 0.02 * k  # right after the training: the trace is still on
        alt = _copy(a).step(t, xy, other)  # the same state, the other lean
        st = a.step(t, xy, one)
        assert st.prediction.confidence > 0.0
        assert st.prediction == alt.prediction
        b.step(t, xy, other)
    assert not np.array_equal(a._z, b._z) and not np.array_equal(a.snn.weights, b.snn.weights)
    assert a.predict(xy) != b.predict(xy)  # what the leans did shows in the next read-out
