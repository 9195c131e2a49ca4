"""The cognition's CPU cuts of cogcpu6 against the paths they replaced: the prediction a step reads
at given places right after it (``CognitivePlatform.step``'s ``read_at``, in the fused kernel) is
``predict`` after that step; a GNG batch's neurons added in one call are those one call per insert
gives; the step's prediction and carried fields are ``LeanPrediction``'s own constructor's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas
from pacavatar.learn.hebbian import ACTION
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform, LeanPrediction, _Population
from pacavatar.learn.snn import SNNConfig, SpikeResponseNetwork


def _trained(seed: int = 3, steps: int = 300) -> CognitivePlatform:
    cog = CognitivePlatform(CognitionConfig(), seed=seed)
    rng = np.random.default_rng(seed)
    cog.observe_free_space(rng.uniform(-3.0, 3.0, (400, 2)))
    for k in range(steps):
        t = 0.02 * k
        xy = np.array([2.0 * np.cos(0.3 * t), 2.0 * np.sin(0.3 * t)])
        lean = np.array([np.sin(0.3 * t), 0.5]) + rng.normal(0.0, 0.02, 2)
        cog.observe_action(lean)
        cog.step(t, xy, lean)
    return cog


def _copy(cog: CognitivePlatform) -> CognitivePlatform:
    meta, arrays = cog.state_dict()
    return CognitivePlatform.from_state(meta, arrays, cog.config)


def test_reading_at_places_after_a_step_is_predict_after_it() -> None:
    base = _trained()
    fused, plain = _copy(base), _copy(base)
    rng = np.random.default_rng(2)
    confident = 0
    carried = LeanPrediction(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.25, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16)
    for k in range(150):
        t = 6.0 + 0.02 * k
        xy = np.array([2.0 * np.cos(0.3 * t), 2.0 * np.sin(0.3 * t)])
        lean = None if k % 9 == 0 else rng.uniform(-0.6, 0.6, 2)
        att = xy + 0.4 if k % 4 == 0 else None
        places = tuple((float(xy[0] + d[0]), float(xy[1] + d[1])) for d in rng.uniform(-0.5, 0.5, (k % 3, 2)))
        for cog in (fused, plain):  # (the GNGs learn on the way: feeds, inserts and the trace's gaps)
            cog.observe_action(lean if lean is not None else np.array([np.nan, np.nan]))
        carry = carried if k % 5 == 0 else None
        st = fused.step(t, xy, lean, att, carry=carry, read_at=places)
        ref = plain.step(t, xy, lean, att, carry=carry)
        assert st.prediction == ref.prediction
        assert np.array_equal(st.spikes, ref.spikes) and np.array_equal(st.neuron_ids, ref.neuron_ids)
        assert np.array_equal(st.active_perceptual, ref.active_perceptual)
        assert np.array_equal(st.active_action, ref.active_action)
        want = tuple(plain.predict(p) for p in places)
        assert fused.read_out == want
        confident += sum(p.confidence > 0.0 for p in want)
    assert confident > 50  # the places read were associated ones, not only "nothing here"
    assert np.array_equal(fused.snn.weights, plain.snn.weights) and np.array_equal(fused._z, plain._z)
    with pytest.raises(ValueError, match="at most 2"):
        fused.step(9.0, np.array([0.0, 0.0]), None, read_at=((0.0, 0.0),) * 3)


def test_a_step_without_places_to_read_reads_none() -> None:
    cog = _trained(steps=60)
    cog.step(2.0, np.array([1.0, 0.0]), np.array([0.1, 0.2]), read_at=((1.0, 0.1),))
    assert len(cog.read_out) == 1
    cog.step(2.02, np.array([1.0, 0.0]), np.array([0.1, 0.2]))
    assert cog.read_out == ()


def test_the_step_prediction_is_the_constructors_dataclass() -> None:
    cog = _trained()
    carried = LeanPrediction(0.0, 0.0, 0.0, 0.4, -0.5, 0.6, 0.7, 0.8, 0.9, 0.25, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16)
    for k, carry in enumerate((None, carried)):
        p = cog.step(7.0 + 0.02 * k, np.array([2.0, 0.1]), np.array([0.2, 0.5]), carry=carry).prediction
        assert type(p) is LeanPrediction and p.confidence > 0.0
        fields = dataclasses.astuple(p)
        assert LeanPrediction(*fields) == p
        if carry is not None:
            assert fields[3:] == dataclasses.astuple(carry)[3:]


def test_a_batch_of_inserts_gets_the_neurons_one_call_per_insert_gives() -> None:
    """``_Population.sync`` adds a batch's neurons in one ``add_neurons`` call: the same ids, in the
    inserts' order, and the same network as one ``add_neuron`` per insert (the old path)."""
    cfg = GNGConfig(max_nodes=40, lambda_steps=20, a_max=10)
    gng = GrowingNeuralGas(cfg, seed=5)
    snn = SpikeResponseNetwork(SNNConfig())
    snn.add_neurons(3, 0)
    ref = SpikeResponseNetwork(SNNConfig())
    ref.add_neurons(3, 0)
    pop = _Population(gng, ACTION)  # (action units inherit no synapses: only the neurons differ)
    rng = np.random.default_rng(0)
    neuron_of: dict[int, int] = {}
    n_batches_with_several = 0
    for _ in range(12):
        gng.partial_fit(rng.uniform(-1.0, 1.0, (90, 2)))
        gng._collect_events()  # (what sync will drain, read before it does: collecting twice adds nothing)
        events = list(gng._pending)
        inserts = [node_id for kind, node_id in events if kind == "insert"]
        n_batches_with_several += len(inserts) > 1
        removed = []
        for kind, node_id in events:  # the old path
            if kind == "insert":
                neuron_of[node_id] = ref.add_neuron(ACTION)
            else:
                removed.append(neuron_of.pop(node_id))
        if removed:
            ref.remove_neurons(removed)
        pop.sync(snn)
        assert {k: v for k, v in pop.neuron_of.items() if k in neuron_of} == neuron_of
        assert set(pop.neuron_of) == set(neuron_of)
        assert np.array_equal(snn.ids, ref.ids) and np.array_equal(snn.groups, ref.groups)
    assert n_batches_with_several > 3
    assert np.array_equal(snn.weights, ref.weights) and snn.n_neurons == ref.n_neurons


def test_sampling_the_free_space_draws_the_cells_nonzero_finds() -> None:
    """``sample_free`` takes the traversable cells from the flat indices: the cells, in the order,
    of ``np.nonzero`` (its old path), so the same seed draws the same points."""
    from pacavatar.perceive.freespace import sample_free
    from pacavatar.perceive.slam.grid import OccupancyGrid

    rng = np.random.default_rng(3)
    for k in range(40):
        h, w = rng.integers(1, 40, 2)
        mask = rng.random((h, w)) < (0.02 if k % 4 == 0 else 0.4)
        if k % 5 == 0:
            mask = np.asfortranarray(mask)
        if not mask.any():
            mask[h // 2, w // 2] = True
        grid = OccupancyGrid(np.zeros((h, w), dtype=np.int8), 0.05, (-1.0, 2.0))
        got = sample_free(grid, 60, np.random.default_rng(k), mask=mask)
        r = np.random.default_rng(k)
        iy, ix = np.nonzero(mask)
        j = r.integers(0, len(ix), size=60)
        u = r.random((60, 2))
        want = np.stack([-1.0 + (ix[j] + u[:, 0]) * 0.05, 2.0 + (iy[j] + u[:, 1]) * 0.05], axis=1)
        assert np.array_equal(got, want)


def test_observing_the_lean_in_the_step_is_observe_action_before_it() -> None:
    """``step(..., observe_lean=True)`` queues the lean as ``observe_action`` right before the step
    would: the same GNG batches, neurons, predictions and state, for arrays, tuples and non-finite
    leans (queued by neither) alike."""
    base = _trained(steps=80)
    folded, plain = _copy(base), _copy(base)
    rng = np.random.default_rng(4)
    for k in range(120):
        t = 3.0 + 0.02 * k
        xy = np.array([1.5 * np.cos(0.4 * t), 1.5 * np.sin(0.4 * t)])
        v = rng.uniform(-0.7, 0.7, 2)
        lean = (float(v[0]), float(v[1])) if k % 3 == 0 else (np.array([np.nan, v[1]]) if k % 17 == 0 else v)
        plain.observe_action(np.asarray(lean, dtype=np.float64))
        ref = plain.step(t, xy, lean)
        st = folded.step(t, xy, lean, observe_lean=True)
        assert st.prediction == ref.prediction and np.array_equal(st.spikes, ref.spikes)
        assert folded._act.n_buffered == plain._act.n_buffered
    (m1, a1), (m2, a2) = folded.state_dict(), plain.state_dict()
    assert m1 == m2 and a1.keys() == a2.keys() and all(np.array_equal(a1[k], a2[k]) for k in a1)
    assert folded.action.n_nodes > base.action.n_nodes or folded.action.n_samples_seen > base.action.n_samples_seen
