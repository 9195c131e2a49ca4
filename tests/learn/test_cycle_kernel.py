"""The platform's fused per-step kernel (``platform._cycle``) against the same step taken from the
separate parts it fuses: the encodings, the read-out and ``SpikeResponseNetwork.step``."""

from __future__ import annotations

import dataclasses

import numpy as np

from pacavatar.learn.platform import CognitionConfig, CognitivePlatform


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


def _by_parts(cog: CognitivePlatform, xy: np.ndarray, lean: np.ndarray | None, att: np.ndarray | None) -> tuple:
    """Steps 3-5 as separate calls (the platform's code before the fused kernel)."""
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
    prediction = cog._predict(p_rows, p_act)
    snn.learning = lean is not None
    spikes = snn.step(h_ext)
    return prediction, spikes, perc.node_ids[p_rows], act.node_ids[a_rows]


def test_the_fused_step_is_the_step_by_parts_bit_for_bit() -> None:
    base = _trained()
    rng = np.random.default_rng(1)
    fused, parts = _copy(base), _copy(base)
    fused.flush()
    parts.flush()
    for k in range(200):
        t = 10.0 + 0.02 * k
        xy = rng.uniform(-2.5, 2.5, 2)
        lean = None if k % 11 == 0 else rng.uniform(-0.6, 0.6, 2)
        att = xy + 0.4 if k % 3 == 0 else None
        # (nothing buffered: neither copy's GNGs move, so only steps 3-5 differ in how they run)
        assert fused._act.n_buffered == parts._act.n_buffered == 0
        ahead = fused.predict(xy + 0.3)
        assert ahead == parts._predict(*parts._perc.encode(xy + 0.3, parts.config.place_k, parts.config.place_sigma_m))
        st = fused.step(t, xy, lean, att)
        prediction, spikes, active_p, active_a = _by_parts(parts, xy, lean, att)
        assert st.prediction == prediction
        assert np.array_equal(st.spikes, spikes)
        assert np.array_equal(st.active_perceptual, active_p) and np.array_equal(st.active_action, active_a)
    assert any(dataclasses.astuple(fused.predict(p))[2] > 0 for p in rng.uniform(-2, 2, (20, 2)))
    assert np.array_equal(fused.snn.weights, parts.snn.weights)
    assert np.array_equal(fused.snn.h, parts.snn.h) and np.array_equal(fused.snn.psp, parts.snn.psp)
    assert not np.array_equal(fused.snn.weights, base.snn.weights)  # it learnt on the way
