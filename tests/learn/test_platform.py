"""The cognitive platform: GNGs grow with the map and the lean, neurons follow nodes, and the
Hebbian association predicts the lean the operator makes at each place."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.learn.hebbian import ACTION, PERCEPTUAL
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform, LeanPrediction

FORWARD = np.array([0.0, 0.8])
TURN = np.array([0.6, 0.3])


def _loop_place(t_s: float, lap_s: float = 20.0) -> np.ndarray:
    """The robot drives around the rectangle x 1..5, y 1..3 once per lap."""
    d = (t_s / lap_s % 1.0) * 12.0
    if d < 4:
        return np.array([1 + d, 1.0])
    if d < 6:
        return np.array([5.0, 1 + (d - 4)])
    if d < 10:
        return np.array([5 - (d - 6), 3.0])
    return np.array([1.0, 3 - (d - 10)])


def _habit(place: np.ndarray) -> np.ndarray:
    """Forward along the long sides, a right-forward lean on the short sides."""
    return TURN if place[0] >= 4.8 or place[0] <= 1.2 else FORWARD


def _drive(cog: CognitivePlatform, n_steps: int, seed: int = 0, lean_noise: float = 0.03) -> None:
    rng = np.random.default_rng(seed)
    for k in range(n_steps):
        t = k * 0.02
        place = _loop_place(t)
        if k % 5 == 0:
            cog.observe_free_space(rng.uniform([0, 0], [6, 4], size=(20, 2)))
        lean = _habit(place) + rng.normal(0, lean_noise, 2)
        cog.observe_action(lean)
        cog.step(t, place, lean)


@pytest.fixture(scope="module")
def trained() -> CognitivePlatform:
    cog = CognitivePlatform(CognitionConfig(), seed=0)
    _drive(cog, 6000)
    return cog


def test_neurons_follow_the_nodes_of_both_gngs(trained: CognitivePlatform) -> None:
    snap = trained.snapshot()
    n_p = trained.perceptual.n_nodes
    n_a = trained.action.n_nodes
    assert n_p == trained.config.perceptual_gng.max_nodes and n_a > 5
    assert trained.snn.n_neurons == n_p + n_a
    groups = dict(zip(snap["neuron_ids"].tolist(), snap["neuron_groups"].tolist()))
    assert {groups[i] for i in snap["perceptual_neurons"].tolist()} == {PERCEPTUAL}
    assert {groups[i] for i in snap["action_neurons"].tolist()} == {ACTION}
    assert len(set(snap["perceptual_neurons"]) | set(snap["action_neurons"])) == n_p + n_a


def test_prediction_is_the_lean_usually_made_at_the_place(trained: CognitivePlatform) -> None:
    for place in ([3.0, 1.0], [3.0, 3.0], [2.0, 1.0], [5.0, 2.0], [1.0, 2.0]):
        p = trained.predict(place, activity=False)  # the association alone
        want = _habit(np.array(place))
        assert np.hypot(p.nx - want[0], p.ny - want[1]) < 0.1, (place, p)
        assert p.confidence > 0.5


def test_within_group_weights_stay_zero_and_association_runs_both_ways(trained) -> None:
    snap = trained.snapshot()
    ids = snap["neuron_ids"]
    g = snap["neuron_groups"]
    W = snap["weights"]
    assert np.all(W[np.ix_(g == PERCEPTUAL, g == PERCEPTUAL)] == 0)
    assert np.all(W[np.ix_(g == ACTION, g == ACTION)] == 0)
    w_max = trained.config.hebbian.w_max
    assert W[np.ix_(g == PERCEPTUAL, g == ACTION)].max() > 0.2 * w_max  # place -> lean
    assert W[np.ix_(g == ACTION, g == PERCEPTUAL)].max() > 0.1 * w_max  # lean -> place
    # lean -> place: the turning lean's neuron points at places on the short sides
    turn_row = int(np.argmin(np.linalg.norm(snap["action_nodes"] - TURN, axis=1)))
    turn_neuron = int(np.flatnonzero(ids == snap["action_neurons"][turn_row])[0])
    place_cols = np.array([int(np.flatnonzero(ids == n)[0]) for n in snap["perceptual_neurons"]])
    strongest = np.argsort(W[turn_neuron, place_cols])[-5:]
    xs = snap["perceptual_nodes"][strongest, 0]
    assert np.all((xs > 4.4) | (xs < 1.6)), xs
    assert np.all(W >= 0) and np.all(trained.config.hebbian.w_max >= W)
    assert ids.shape == g.shape


def test_snapshot_is_consistent(trained: CognitivePlatform) -> None:
    snap = trained.snapshot()
    assert snap["perceptual_nodes"].shape == (trained.perceptual.n_nodes, 2)
    assert snap["perceptual_edges"].max() < trained.perceptual.n_nodes
    assert snap["action_nodes"].shape == (trained.action.n_nodes, 2)
    assert snap["raster_t_s"].shape == snap["raster_neuron_id"].shape
    assert snap["raster_t_s"].size > 1000
    assert set(snap["raster_neuron_id"].tolist()) <= set(snap["neuron_ids"].tolist()) | set(
        range(int(snap["neuron_ids"].max()) + 1)
    )
    assert np.all(np.diff(snap["raster_t_s"]) >= 0)


def test_perceptual_map_grows_with_the_free_space() -> None:
    cog = CognitivePlatform(CognitionConfig(), seed=1)
    rng = np.random.default_rng(1)
    for k in range(500):  # the map so far: one 2 m x 2 m room
        cog.observe_free_space(rng.uniform([0, 0], [2, 2], size=(20, 2)))
        cog.step(k * 0.02, np.array([1.0, 1.0]), None)
    assert cog.perceptual.nodes[:, 0].max() < 2.0
    n_small = cog.perceptual.n_nodes
    for k in range(500, 1500):  # the map grew: a corridor to x = 6 m
        cog.observe_free_space(rng.uniform([0, 0], [6, 2], size=(20, 2)))
        cog.step(k * 0.02, np.array([1.0, 1.0]), None)
    assert cog.perceptual.nodes[:, 0].max() > 5.0
    assert cog.perceptual.n_nodes > n_small
    assert cog.snn.n_neurons == cog.perceptual.n_nodes + cog.action.n_nodes


def test_no_learning_without_a_lean(trained: CognitivePlatform) -> None:
    w_before = trained.snn.weights
    state = trained.step(1000.0, np.array([3.0, 1.0]), None)
    assert state.active_action.size == 0
    assert state.active_perceptual.size == trained.config.place_k
    np.testing.assert_array_equal(trained.snn.weights, w_before)
    assert isinstance(trained.prediction(state), LeanPrediction)


def test_untrained_platform_predicts_nothing() -> None:
    cog = CognitivePlatform(seed=0)
    s = cog.step(0.0, np.array([0.0, 0.0]), np.array([0.0, 0.5]))
    assert s.prediction == LeanPrediction(0.0, 0.0, 0.0)
    assert s.spikes.shape == (0,)
    cog.observe_free_space(np.random.default_rng(0).random((40, 2)))
    cog.flush()
    assert cog.perceptual.n_nodes >= 2 and cog.snn.n_neurons == cog.perceptual.n_nodes
    assert cog.predict([0.5, 0.5]).confidence == 0.0  # places known, no lean associated yet


def test_a_place_revisited_with_a_new_lean_forgets_the_old_one() -> None:
    cog = CognitivePlatform(CognitionConfig(), seed=2)
    rng = np.random.default_rng(2)
    pts = rng.uniform([0, 0], [2, 2], size=(2000, 2))
    cog.observe_free_space(pts)
    cog.flush()
    here = np.array([1.0, 1.0])
    for lean, start in ((np.array([0.0, 0.8]), 0), (np.array([-0.6, 0.0]), 1500)):
        for k in range(start, start + 1500):
            cog.observe_action(lean + rng.normal(0, 0.02, 2))
            cog.step(k * 0.02, here, lean)
        p = cog.predict(here, activity=False)
        assert np.hypot(p.nx - lean[0], p.ny - lean[1]) < 0.15, (lean, p)


def test_non_finite_place_or_lean_counts_as_unknown(trained: CognitivePlatform) -> None:
    w_before = trained.snn.weights
    s = trained.step(2000.0, np.array([np.nan, 1.0]), np.array([0.0, np.inf]))
    assert s.active_perceptual.size == 0 and s.active_action.size == 0
    assert s.prediction.confidence == 0.0
    np.testing.assert_array_equal(trained.snn.weights, w_before)


# --- the coding regime ------------------------------------------------------------------------
def _regime(cog: CognitivePlatform, n_steps: int, seed: int = 3, lap_s: float = 200.0) -> dict[str, float]:
    """Drive the loop at a robot's pace (12 m in ``lap_s``: 0.06 m/s, as in a session, so each
    place stays coded for seconds) and measure, per step, which neurons fire relative to the
    place and the lean."""
    rng = np.random.default_rng(seed)
    g = None
    frac_p, frac_a, off_code = [], [], 0
    for k in range(n_steps):
        t = k * 0.02
        place = _loop_place(t, lap_s)
        if k % 5 == 0:
            cog.observe_free_space(rng.uniform([0, 0], [6, 4], size=(20, 2)))
        lean = _habit(place) + rng.normal(0, 0.03, 2)
        cog.observe_action(lean)
        s = cog.step(t, place, lean)
        if k < n_steps // 2 or s.spikes.size == 0:
            continue  # the second half, once both GNGs have grown
        g = cog.snn.groups
        frac_p.append(s.spikes[g == PERCEPTUAL].mean())
        frac_a.append(s.spikes[g == ACTION].mean())
        fired = set(s.neuron_ids[s.spikes].tolist())
        coded = {cog._perc.neuron_of[int(i)] for i in s.active_perceptual} | {
            cog._act.neuron_of[int(i)] for i in s.active_action
        }
        off_code += len(fired - coded)
    return {"perceptual": float(np.mean(frac_p)), "action": float(np.mean(frac_a)), "off_code": off_code}


def test_only_the_place_and_the_lean_neurons_fire() -> None:
    """A small moving set codes the place, another the lean; the association never ignites a
    neuron by itself. The saturated network of e5ff54a (w_max 0.3, every neuron firing) fails
    each assertion: there 99 % of the action neurons fired at every step."""
    cog = CognitivePlatform(CognitionConfig(), seed=0)
    r = _regime(cog, 6000)
    assert r["perceptual"] < 3 / cog.perceptual.n_nodes  # at most the place_k driven ones
    assert r["action"] < 3 / cog.action.n_nodes
    assert r["off_code"] == 0
    a = cog.activity()
    assert a["perceptual_coded_share"] == 1.0 and a["action_coded_share"] == 1.0
    assert 0.0 < a["perceptual_active_fraction"] < 0.05 and 0.0 < a["action_active_fraction"] < 0.15
    # the place -> lean weights are place-specific: no action column is strong for every place
    snap = cog.snapshot()
    idx = {int(n): i for i, n in enumerate(snap["neuron_ids"])}
    block = snap["weights"][np.ix_([idx[int(n)] for n in snap["perceptual_neurons"]],
                                   [idx[int(n)] for n in snap["action_neurons"]])]  # fmt: skip
    rows = block[block.max(axis=1) > 0.0]
    strong = rows >= 0.5 * rows.max(axis=1, keepdims=True)  # the leans each place points at
    assert rows.shape[0] > 10 and strong.mean(axis=0).max() < 0.8


def test_a_saturating_association_is_refused() -> None:
    from pacavatar.learn.hebbian import HebbianConfig

    with pytest.raises(ValueError, match="saturates"):
        CognitionConfig(hebbian=HebbianConfig(eta=0.05, w_max=0.3))  # e5ff54a's default
    with pytest.raises(ValueError, match="attention_gain"):
        CognitionConfig(attention_gain=0.5)


def test_prediction_is_read_before_the_lean_is_learned() -> None:
    """Held out: the prediction a step returns does not contain that step's lean (standing, so the
    standing code's read-out is in it too: two platforms fed alike up to a last, different lean)."""
    preds = []
    for last in (np.array([-0.9, 0.0]), np.array([0.9, 0.5])):
        cog = CognitivePlatform(CognitionConfig(), seed=4)
        cog.observe_free_space(np.random.default_rng(4).uniform([0, 0], [2, 2], size=(2000, 2)))
        cog.flush()
        here = np.array([1.0, 1.0])
        for k in range(600):
            cog.observe_action(np.array([0.0, 0.8]))
            cog.step(k * 0.02, here, np.array([0.0, 0.8]))
        assert cog._stance  # the robot stood: the standing memory is read
        preds.append(cog.step(12.0, here, last).prediction)
    assert preds[0] == preds[1] and preds[0].confidence > 0


def test_attention_primes_perceptual_neurons_below_threshold(trained: CognitivePlatform) -> None:
    w_before = trained.snn.weights
    far = np.array([3.0, 3.0])
    for k in range(50):
        s = trained.step(3000.0 + k * 0.02, None, None, attention_xy_m=far)
        assert not s.spikes.any()  # primed, never fired by attention alone
    rows = trained._perc.encode(far, 3, trained.config.place_sigma_m)[0]
    assert np.all(trained.snn.h[trained._perc.neuron_index[rows]] > 0.0)
    np.testing.assert_array_equal(trained.snn.weights, w_before)


def test_association_samples_survive_the_state(trained: CognitivePlatform) -> None:
    trained.association_samples.append((1.0, 2.0, 0.1, 0.5))
    meta, arrays = trained.state_dict()
    back = CognitivePlatform.from_state(meta, arrays, trained.config)
    assert list(back.association_samples)[-1] == (1.0, 2.0, 0.1, 0.5)


def _habit_place(
    seed: int, lean: np.ndarray, steps: int = 600, config: CognitionConfig | None = None
) -> tuple[CognitivePlatform, np.ndarray]:
    """A platform whose action GNG knows the leans of [-1, 1]^2 and whose place (1, 1) has been
    associated with ``lean`` for ``steps`` steps (the robot standing there)."""
    rng = np.random.default_rng(seed)
    cog = CognitivePlatform(config or CognitionConfig(), seed=seed)
    cog.observe_free_space(rng.uniform([0, 0], [2, 2], size=(2000, 2)))
    cog.observe_action(rng.uniform(-1, 1, size=(3000, 2)))
    cog.flush()
    here = np.array([1.0, 1.0])
    for k in range(steps):
        cog.observe_action(lean)
        cog.step(k * 0.02, here, lean)
    return cog, here


def test_the_readout_adds_what_the_operator_is_doing_to_the_habit_of_the_place() -> None:
    """The population vector reads the association and the action population's recent activity:
    after the operator changes their lean at a known place the prediction moves toward the new
    lean at once (the association alone still gives the habit), and a gap forgets the activity."""
    habit, now = np.array([0.0, 0.8]), np.array([-0.6, 0.2])
    cog, here = _habit_place(5, habit, config=CognitionConfig(stance_speed_mps=0.0))  # (no standing code)
    t = 600 * 0.02
    for k in range(10):  # 0.2 s of the new lean: the association has barely learned it
        cog.observe_action(now)
        cog.step(t + k * 0.02, here, now)
    assoc = cog.predict(here, activity=False)
    both = cog.predict(here)
    d_assoc = np.hypot(assoc.nx - now[0], assoc.ny - now[1])
    d_both = np.hypot(both.nx - now[0], both.ny - now[1])
    assert d_both < 0.9 * d_assoc, (assoc, both)
    assert both.confidence == assoc.confidence  # the confidence is the place's alone
    # a step after a gap (a new session) starts with no activity: the association alone
    s = cog.step(t + 5.0, here, None)
    assert (s.prediction.nx, s.prediction.ny) == (assoc.nx, assoc.ny)


def test_the_readout_trace_survives_the_state() -> None:
    cog, here = _habit_place(6, np.array([0.3, 0.5]), steps=300)
    meta, arrays = cog.state_dict()
    back = CognitivePlatform.from_state(meta, arrays, cog.config)
    a, b = cog.step(6.0, here, np.array([0.3, 0.5])), back.step(6.0, here, np.array([0.3, 0.5]))
    assert a.prediction == b.prediction
    np.testing.assert_array_equal(a.spikes, b.spikes)


def test_a_unit_inserted_next_to_an_associated_place_inherits_its_association() -> None:
    """A perceptual unit inserted between associated units (eq. 10) starts with the mean of their
    synapses, so the place does not lose its prediction to units born after the robot left."""
    cog = CognitivePlatform(CognitionConfig(), seed=1)
    rng = np.random.default_rng(1)
    cog.observe_free_space(rng.uniform([0, 0], [2, 2], size=(2000, 2)))
    cog.flush()
    here = np.array([1.0, 1.0])
    for k in range(300):
        cog.observe_action(np.array([0.0, 0.8]))
        cog.step(k * 0.02, here, np.array([0.0, 0.8]))
    old = set(cog.perceptual.node_ids.tolist())
    snn = cog.snn
    post = np.array([snn.index_of(n) for n in cog._act.neuron_of.values()])

    def mass(node_id: int) -> float:
        return float(snn.weights_view[snn.index_of(cog._perc.neuron_of[node_id]), post].sum())

    cog.observe_free_space(rng.uniform([0, 0], [2, 2], size=(3000, 2)))
    cog.flush()
    nodes, ids, edges = cog.perceptual.nodes, cog.perceptual.node_ids, cog.perceptual.edges
    new_near = [r for r in range(ids.size) if int(ids[r]) not in old and np.linalg.norm(nodes[r] - here) < 0.6]
    assert new_near, "no unit was inserted near the place"
    checked = 0
    for r in new_near:
        nbr = np.concatenate([edges[edges[:, 0] == r, 1], edges[edges[:, 1] == r, 0]])
        if any(int(ids[j]) in old and mass(int(ids[j])) > 0 for j in nbr):
            assert mass(int(ids[r])) > 0.0
            checked += 1
    assert checked > 0


def test_inherit_synapses_takes_the_mean_both_ways() -> None:
    from pacavatar.learn.snn import SpikeResponseNetwork

    W = np.arange(16, dtype=float).reshape(4, 4) / 100
    np.fill_diagonal(W, 0.0)
    net = SpikeResponseNetwork(n_neurons=4, weights=W)
    net.inherit_synapses(3, [0, 1])
    got = net.weights
    np.testing.assert_allclose(got[3, 2], (W[0, 2] + W[1, 2]) / 2)
    np.testing.assert_allclose(got[2, 3], (W[2, 0] + W[2, 1]) / 2)
    assert got[3, 3] == 0.0 and got[3, 0] == got[0, 3] == got[3, 1] == 0.0
    np.testing.assert_allclose(got[:3, :3], W[:3, :3])


def test_the_control_rate_prediction_is_the_dataclass_built_by_its_constructor() -> None:
    """``lean_prediction`` (the slots' setters, not the frozen ``__init__``) gives the object the
    constructor gives, with three arguments (the defaults) and with all sixteen, and it skips no
    ``__post_init__``: a field or a check added to ``msgs.LeanPrediction`` fails here first."""
    import dataclasses
    import pickle

    from pacavatar.learn.platform import LeanPrediction, lean_prediction

    assert not hasattr(LeanPrediction, "__post_init__")
    assert len(dataclasses.fields(LeanPrediction)) == 16
    rng = np.random.default_rng(2)
    for n in (3, 16):
        v = [float(x) for x in rng.normal(size=n)]
        fast, ref = lean_prediction(*v), LeanPrediction(*v)
        assert type(fast) is LeanPrediction and fast == ref and hash(fast) == hash(ref)
        assert dataclasses.astuple(fast) == dataclasses.astuple(ref) and repr(fast) == repr(ref)
        assert pickle.loads(pickle.dumps(fast)) == ref
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.nx = 0.0  # type: ignore[misc]


def test_inheriting_a_batch_is_inheriting_pair_by_pair() -> None:
    """``inherit_synapses_of`` (the new units of one GNG batch) leaves the weights and the synaptic
    input ``inherit_synapses`` leaves called pair by pair, bit for bit, with the synaptic input
    recomputed once: a later pair reads what an earlier one wrote (here the first new neuron is
    a source of the second); a pair with no source other than itself changes nothing."""
    from pacavatar.learn.snn import SpikeResponseNetwork

    rng = np.random.default_rng(7)
    W = rng.uniform(0.0, 0.03, (8, 8))
    np.fill_diagonal(W, 0.0)
    pairs = [(5, [0, 1]), (6, [5, 2, 3]), (7, [7])]
    one, batch = (SpikeResponseNetwork(n_neurons=8, weights=W.copy()) for _ in range(2))
    H = rng.uniform(0.0, 2.0, (5, 8))
    for net in (one, batch):
        net.run(H)  # (PSPs, so the synaptic input is not zero)
    for n, src in pairs:
        one.inherit_synapses(n, src)
    batch.inherit_synapses_of(pairs)
    assert np.array_equal(one.weights, batch.weights)
    assert np.array_equal(one._S, batch._S) and np.any(batch._S != 0.0)
    assert not np.array_equal(batch.weights, W)


def test_the_raster_keeps_the_last_spikes_in_order_across_the_ring() -> None:
    """The spike raster is a ring of arrays: the snapshot lists the ``raster_capacity`` most recent
    (time, neuron) spikes oldest first, as a deque of the step's spikes would hold them."""
    from collections import deque

    cog = CognitivePlatform(CognitionConfig(raster_capacity=37), seed=0)
    rng = np.random.default_rng(1)
    kept: deque[tuple[float, int]] = deque(maxlen=37)
    for k in range(400):
        t = k * 0.02
        place = _loop_place(t)
        if k % 5 == 0:
            cog.observe_free_space(rng.uniform([0, 0], [6, 4], size=(20, 2)))
        lean = _habit(place) + rng.normal(0, 0.03, 2)
        cog.observe_action(lean)
        state = cog.step(t, place, lean)
        kept.extend((t, int(i)) for i in state.neuron_ids[state.spikes])
        if k in (3, 150, 399):
            snap = cog.snapshot()
            assert snap["raster_t_s"].tolist() == [a for a, _ in kept]
            assert snap["raster_neuron_id"].tolist() == [b for _, b in kept]
    assert cog._raster_n > 3 * 37  # (the ring went round several times)


def _start_sessions(config: CognitionConfig, sessions: int) -> tuple[CognitivePlatform, list[float]]:
    """``sessions`` sessions on one course: the robot stands at the start (0.5, 1) for 1 s while the
    operator ramps up from rest (0 -> 0.8 forward over 0.8 s), then drives along y = 1 at 0.1 m/s
    leaning 0.8 forward. Returns the platform and, for the last session, the first scoring instant's
    errors (the 1-s mean lean ahead as the target): [platform, constant (the first lean)]."""
    rng = np.random.default_rng(11)
    cog = CognitivePlatform(config, seed=11)
    cog.observe_free_space(rng.uniform([0, 0], [4, 2], size=(3000, 2)))
    cog.observe_action(rng.uniform(-1, 1, size=(3000, 2)))
    cog.flush()
    errs: list[float] = []
    for s in range(sessions):
        leans, preds = [], []
        for k in range(600):  # 12 s
            t = 16.0 + 0.02 * k  # every session's clock starts again: a gap
            ramp = min(1.0, 0.02 * k / 0.8)
            lean = np.array([0.0, 0.8 * ramp]) + rng.normal(0, 0.01, 2)
            x = 0.5 if 0.02 * k < 1.0 else 0.5 + 0.1 * (0.02 * k - 1.0)
            cog.observe_action(lean)
            st = cog.step(t, np.array([x, 1.0]), lean)
            leans.append(lean)
            preds.append((st.prediction.nx, st.prediction.ny))
        if s == sessions - 1:  # the first instant is the second step (the constant needs a lean)
            target = np.mean(leans[2:52], axis=0)
            errs = [float(np.hypot(*(np.array(preds[1]) - target))), float(np.hypot(*(leans[0] - target)))]
    return cog, errs


def test_a_returning_model_at_a_standing_start_predicts_no_worse_than_the_constant() -> None:
    """The start of a session: the robot stands while the operator ramps up from rest. The passing
    association there holds the departure lean (0.8); the standing code learnt in the earlier
    sessions what the operator does in the second after a standing moment at this place, so the
    returning model predicts the ramp's mean at least as well as the constant (the lean so far),
    and far better than the association without it."""
    _, with_code = _start_sessions(CognitionConfig(), 3)
    _, without = _start_sessions(CognitionConfig(stance_speed_mps=0.0), 3)
    assert with_code[0] <= with_code[1], with_code
    assert with_code[0] < 0.5 * without[0], (with_code, without)


def test_the_standing_code_is_place_specific() -> None:
    """Standing far (> 3 place widths) from where the robot stood before reads the association
    alone; the standing memory survives the model folder's state."""
    cog, _ = _start_sessions(CognitionConfig(), 2)
    assert len(cog._stance) == 1
    off, _ = _start_sessions(CognitionConfig(stance_speed_mps=0.0), 2)
    far = np.array([3.0, 1.0])  # on the course, 2.5 m from the start
    a = cog.step(40.0, far, np.array([0.0, 0.8])).prediction
    b = off.step(40.0, far, np.array([0.0, 0.8])).prediction
    assert (a.nx, a.ny) == (b.nx, b.ny)
    meta, arrays = cog.state_dict()
    back = CognitivePlatform.from_state(meta, arrays, cog.config)
    assert back._stance == cog._stance
    start = np.array([0.5, 1.0])
    assert (
        cog.step(60.0, start, np.array([0.0, 0.0])).prediction
        == back.step(60.0, start, np.array([0.0, 0.0])).prediction
    )
