"""Growing neural gas: the numba kernels against a plain-Python transcription of the algorithm."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas


class ReferenceGNG:
    """Steps 0-10 of the paper / Fritzke (1995) / GNG-U, one step per line, dicts and sets.

    Keyed by node id; errors decayed explicitly every step (eq. 14).
    """

    def __init__(self, cfg: GNGConfig, r1: np.ndarray, r2: np.ndarray) -> None:
        self.c = cfg
        self.r = {0: r1.astype(float).copy(), 1: r2.astype(float).copy()}  # step 0
        self.E = {0: 0.0, 1: 0.0}
        self.U = {0: 0.0, 1: 0.0}
        self.age: dict[frozenset[int], int] = {}
        self.adj: dict[int, set[int]] = {0: set(), 1: set()}
        self.next_id = 2
        self.step_no = 0

    def nbrs(self, i: int) -> list[int]:
        return sorted(self.adj[i])

    def connect(self, a: int, b: int) -> None:
        self.age[frozenset((a, b))] = 0  # eq. (5)
        self.adj[a].add(b)
        self.adj[b].add(a)

    def disconnect(self, a: int, b: int) -> None:
        del self.age[frozenset((a, b))]
        self.adj[a].discard(b)
        self.adj[b].discard(a)

    def age_edges(self, s1: int) -> None:
        for j in self.adj[s1]:
            self.age[frozenset((s1, j))] += 1  # eq. (9)

    def remove_node(self, u: int) -> None:
        del self.r[u], self.E[u], self.U[u], self.adj[u]

    def fit(self, v: np.ndarray) -> None:
        c = self.c
        ids = sorted(self.r)
        d2 = {i: float(np.sum((v - self.r[i]) ** 2)) for i in ids}  # eq. (4)
        order = sorted(ids, key=lambda i: d2[i])
        s1, s2 = order[0], order[1]  # eqs. (2)-(3)
        measure = (lambda x: x) if c.error == "squared" else np.sqrt
        paper = c.order == "paper"
        if paper:
            self.connect(s1, s2)
        else:
            self.age_edges(s1)
        self.E[s1] += measure(d2[s1])  # eq. (6)
        if c.utility_k is not None:
            self.U[s1] += measure(d2[s2]) - measure(d2[s1])  # GNG-U utility
        delta = v - self.r[s1]
        self.r[s1] = self.r[s1] + c.eta1 * delta  # eq. (7)
        for j in self.nbrs(s1):
            if c.neighbour_rule == "fritzke":
                self.r[j] = self.r[j] + c.eta2 * (v - self.r[j])  # eq. (8), Fritzke
            else:
                self.r[j] = self.r[j] + c.eta2 * delta  # eq. (8) as printed
        if paper:
            self.age_edges(s1)
        else:
            self.connect(s1, s2)
        for j in [j for j in self.nbrs(s1) if self.age[frozenset((s1, j))] > c.a_max]:  # step 7
            self.disconnect(s1, j)
            if not self.nbrs(j) and len(self.r) > 2:
                self.remove_node(j)
        self.step_no += 1
        if c.lambda_steps and self.step_no % c.lambda_steps == 0:  # step 8
            self.utility_removal()
            q = max(sorted(self.r), key=lambda i: self.E[i])
            self.insert(q)
        elif c.error_threshold is not None and s1 in self.r and self.E[s1] > c.error_threshold:
            self.utility_removal()
            if s1 in self.r:
                self.insert(s1)
        for i in self.r:  # step 9, eq. (14)
            self.E[i] -= c.beta * self.E[i]
            self.U[i] -= c.beta * self.U[i]

    def utility_removal(self) -> None:
        if self.c.utility_k is None or len(self.r) <= 2:
            return
        ids = sorted(self.r)
        u = min(ids, key=lambda i: self.U[i])
        if max(self.E.values()) > self.c.utility_k * self.U[u]:
            former = self.nbrs(u)
            for j in former:
                self.disconnect(u, j)
            self.remove_node(u)
            for j in former:
                if not self.nbrs(j) and len(self.r) > 2:
                    self.remove_node(j)

    def insert(self, l: int) -> None:
        if len(self.r) >= self.c.max_nodes or not self.nbrs(l):
            return
        m = max(self.nbrs(l), key=lambda j: self.E[j])  # 8.i
        n = self.next_id
        self.next_id += 1
        self.r[n] = 0.5 * (self.r[l] + self.r[m])  # eq. (10)
        self.adj[n] = set()
        self.disconnect(l, m)  # 8.iii
        self.connect(n, l)
        self.connect(n, m)
        self.E[l] *= self.c.alpha  # eq. (11)
        self.E[m] *= self.c.alpha  # eq. (12)
        self.E[n] = 0.5 * (self.E[l] + self.E[m]) if self.c.new_error == "mean" else self.E[l]
        self.U[n] = 0.5 * (self.U[l] + self.U[m])


def _compare(cfg: GNGConfig, X: np.ndarray, seed: int = 0) -> tuple[GrowingNeuralGas, ReferenceGNG]:
    gng = GrowingNeuralGas(cfg, seed=seed)
    a, b = np.random.default_rng(seed).choice(X.shape[0], size=2, replace=False)
    ref = ReferenceGNG(cfg, X[a], X[b])
    gng.partial_fit(X)
    for v in X:
        ref.fit(v)
    ids = gng.node_ids
    assert sorted(ids.tolist()) == sorted(ref.r)
    np.testing.assert_allclose(gng.nodes, np.array([ref.r[int(i)] for i in ids]), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(gng.errors, [ref.E[int(i)] for i in ids], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(gng.utilities, [ref.U[int(i)] for i in ids], rtol=1e-8, atol=1e-10)
    edges = {frozenset((int(ids[i]), int(ids[j]))) for i, j in gng.edges}
    assert edges == set(ref.age)
    ages = {frozenset((int(ids[i]), int(ids[j]))): int(a) for (i, j), a in zip(gng.edges, gng.edge_ages)}
    assert ages == ref.age
    return gng, ref


CFG = GNGConfig(max_nodes=40, lambda_steps=30, a_max=20)


@pytest.mark.parametrize(
    "cfg",
    [
        CFG,
        GNGConfig.fritzke(max_nodes=40, lambda_steps=30, a_max=20),
        GNGConfig.paper(error_threshold=0.05, max_nodes=40, a_max=20, error="distance"),
        replace(CFG, neighbour_rule="printed"),
        replace(CFG, utility_k=2.0),
        replace(CFG, error_threshold=0.2),
    ],
    ids=["default", "fritzke", "paper", "printed-eq8", "gng-u", "lambda+threshold"],
)
def test_kernel_matches_the_reference(cfg: GNGConfig) -> None:
    X = np.random.default_rng(3).random((1500, 2))
    gng, ref = _compare(cfg, X)
    assert gng.n_nodes > 10  # the network did grow: the comparison covers insertions


def test_kernel_matches_the_reference_with_removals() -> None:
    # a small a_max on a moving distribution makes edges expire and units become isolated
    rng = np.random.default_rng(4)
    X = np.concatenate([rng.random((1500, 3)) * 0.3, rng.random((1500, 3)) * 0.3 + 0.7])
    cfg = GNGConfig(max_nodes=30, lambda_steps=40, a_max=8, utility_k=1.5)
    gng, _ = _compare(cfg, X)
    assert any(k == "remove" for k, _ in gng.drain_events())


def test_per_sample_calls_equal_one_batch() -> None:
    X = np.random.default_rng(5).random((4000, 3))
    a = GrowingNeuralGas(CFG, seed=1).partial_fit(X)
    b = GrowingNeuralGas(CFG, seed=1)
    b.partial_fit(X[:2])
    for x in X[2:]:
        b.partial_fit(x)
    # same data, different initialisation draw (first batch of 2 vs 4000): compare with a batch
    # that starts the same way
    c = GrowingNeuralGas(CFG, seed=1)
    c.partial_fit(X[:2])
    c.partial_fit(X[2:])
    np.testing.assert_array_equal(b.nodes, c.nodes)
    np.testing.assert_array_equal(b.edges, c.edges)
    assert a.n_nodes == b.n_nodes == CFG.max_nodes


def test_events_follow_the_node_ids() -> None:
    rng = np.random.default_rng(6)
    gng = GrowingNeuralGas(GNGConfig(max_nodes=25, lambda_steps=30, a_max=10, utility_k=1.5), seed=0)
    live: set[int] = set()
    for k in range(20):
        centre = np.array([np.cos(k / 3), np.sin(k / 3)])
        gng.partial_fit(centre + 0.1 * rng.standard_normal((500, 2)))
        for kind, node_id in gng.drain_events():
            if kind == "insert":
                assert node_id not in live
                live.add(node_id)
            else:
                live.remove(node_id)
        assert live == set(gng.node_ids.tolist())
    assert gng.drain_events() == []
    some = int(gng.node_ids[3])
    assert gng.index_of(some) == 3
    with pytest.raises(KeyError):
        gng.index_of(10**9)


def test_event_buffer_overflow_is_drained_transparently() -> None:
    # many insert/remove events in one batch: more than the kernel's event buffer holds
    rng = np.random.default_rng(7)
    cfg = GNGConfig(max_nodes=10, lambda_steps=2, a_max=1, utility_k=0.5)
    gng = GrowingNeuralGas(cfg, seed=0)
    gng.partial_fit(rng.random((20000, 2)))
    events = gng.drain_events()
    n_ins = sum(k == "insert" for k, _ in events)
    n_rem = sum(k == "remove" for k, _ in events)
    assert n_ins - n_rem == gng.n_nodes
    assert len(events) > 4 * cfg.max_nodes + 64  # more than one buffer's worth


def test_save_load_continues_identically(tmp_path) -> None:
    X = np.random.default_rng(8).random((6000, 2))
    a = GrowingNeuralGas(CFG, seed=2).partial_fit(X[:3000])
    a.save(tmp_path / "gng.npz")
    b = GrowingNeuralGas.load(tmp_path / "gng.npz")
    assert b.config == a.config
    a.partial_fit(X[3000:])
    b.partial_fit(X[3000:])
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.edges, b.edges)
    assert a.drain_events() == b.drain_events()


def test_quality_metrics_match_brute_force() -> None:
    rng = np.random.default_rng(9)
    gng = GrowingNeuralGas(GNGConfig(max_nodes=50), seed=0).partial_fit(rng.random((20000, 2)))
    Y = rng.random((2000, 2))
    d = np.linalg.norm(Y[:, None, :] - gng.nodes[None], axis=2)
    order = np.argsort(d, axis=1)
    assert gng.quantization_error(Y) == pytest.approx(np.mean(d[np.arange(2000), order[:, 0]]))
    edges = {tuple(e) for e in gng.edges.tolist()}
    pairs = [tuple(sorted(p)) for p in order[:, :2].tolist()]
    assert gng.topographic_error(Y) == pytest.approx(np.mean([p not in edges for p in pairs]))
    rows, dist = gng.nearest(Y[:10], k=3)
    np.testing.assert_array_equal(rows, order[:10, :3])
    np.testing.assert_allclose(dist, np.take_along_axis(d[:10], order[:10, :3], 1))
    assert gng.winner(Y[0]) == order[0, 0]
    # a trained network quantises a uniform square well
    assert gng.quantization_error(Y) < 0.08


def test_gng_u_follows_a_moving_distribution_and_plain_gng_does_not() -> None:
    rng = np.random.default_rng(10)
    first = rng.random((30000, 2)) * 0.4
    second = rng.random((30000, 2)) * 0.4 + 0.6
    plain = GrowingNeuralGas(GNGConfig(max_nodes=40), seed=0).partial_fit(first).partial_fit(second)
    gng_u = GrowingNeuralGas(GNGConfig(max_nodes=40, utility_k=3.0), seed=0)
    gng_u.partial_fit(first).partial_fit(second)
    assert np.all(gng_u.nodes > 0.5)  # every unit moved to where the data is now
    assert np.sum(np.all(plain.nodes < 0.45, axis=1)) > 5  # plain GNG keeps dead units


def test_nonfinite_sample_raises_after_learning_the_ones_before() -> None:
    X = np.random.default_rng(11).random((100, 2))
    X[60] = np.nan
    gng = GrowingNeuralGas(CFG, seed=0)
    with pytest.raises(ValueError, match="index 60"):
        gng.partial_fit(X)
    assert gng.n_samples_seen == 60


def test_config_validation_and_shapes() -> None:
    with pytest.raises(ValueError):
        GNGConfig(lambda_steps=None, error_threshold=None)
    with pytest.raises(ValueError):
        GNGConfig(error="cubed")  # type: ignore[arg-type]
    gng = GrowingNeuralGas(CFG)
    with pytest.raises(RuntimeError):
        gng.quantization_error(np.zeros((3, 2)))
    gng.partial_fit(np.zeros((0, 2)))
    assert gng.n_nodes == 0
    gng.partial_fit(np.array([0.5, 0.5]))
    gng.partial_fit(np.array([0.1, 0.2]))
    assert gng.n_nodes == 2
    with pytest.raises(ValueError):
        gng.partial_fit(np.zeros((4, 3)))


@settings(max_examples=30, deadline=None)
@given(
    data=st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=2, max_size=400),
    a_max=st.integers(1, 30),
    lam=st.integers(1, 40),
)
def test_invariants_hold_for_any_input(data: list[tuple[float, float]], a_max: int, lam: int) -> None:
    cfg = GNGConfig(max_nodes=12, a_max=a_max, lambda_steps=lam, utility_k=2.0)
    gng = GrowingNeuralGas(cfg, seed=0).partial_fit(np.array(data))
    n = gng.n_nodes
    assert 2 <= n <= cfg.max_nodes
    e = gng.edges
    assert np.all(e[:, 0] < e[:, 1]) and np.all(e < n)
    assert np.all(gng.edge_ages >= 0) and np.all(gng.edge_ages <= a_max + 1)
    assert np.all(np.isfinite(gng.nodes)) and np.all(gng.errors >= 0)
    ev = gng.drain_events()
    assert sum(k == "insert" for k, _ in ev) - sum(k == "remove" for k, _ in ev) == n


def test_initial_units_are_never_drawn_from_non_finite_samples() -> None:
    X = np.random.default_rng(12).random((50, 2))
    X[10:] = np.nan
    for seed in range(20):
        gng = GrowingNeuralGas(CFG, seed=seed)
        with pytest.raises(ValueError, match="index 10"):
            gng.partial_fit(X)
        assert gng.n_nodes == 2 and np.all(np.isfinite(gng.nodes))
    with pytest.raises(ValueError, match="index 0"):
        GrowingNeuralGas(CFG).partial_fit(np.full((3, 2), np.inf))


@pytest.mark.parametrize("per_sample", [False, True])
def test_a_full_event_buffer_never_processes_a_sample_twice(per_sample: bool) -> None:
    # fill the event buffer to just below the kernel's reserve, then learn one sample: the
    # kernel refuses it, Python drains the events and the sample is learnt exactly once
    rng = np.random.default_rng(13)
    cfg = GNGConfig(max_nodes=10, lambda_steps=2, a_max=1, utility_k=0.5)
    gng = GrowingNeuralGas(cfg, seed=0).partial_fit(rng.random((50, 2)))
    gng.drain_events()
    from pacavatar.learn import _gng_kernels as k

    gng._I[k.I_N_EVENTS] = gng._I[k.I_EVENT_CAP] - (2 * cfg.max_nodes + 4) + 1
    seen = gng.n_samples_seen
    x = rng.random(2)
    gng.partial_fit(x if per_sample else x[None, :])
    assert gng.n_samples_seen == seen + 1


def test_edges_are_found_again_after_learning_and_handed_out_as_copies() -> None:
    """``edges`` is cached between learning steps: the same pairs as found from the edge ages, new
    ones after more samples, and a caller's changes to the array it got do not reach the next."""
    rng = np.random.default_rng(3)
    gng = GrowingNeuralGas(GNGConfig(max_nodes=30, lambda_steps=20), seed=0)
    for _ in range(5):
        gng.partial_fit(rng.uniform(0, 1, size=(150, 2)))
        e = gng.edges
        live = np.flatnonzero(gng._views()[7] >= 0)
        sub = gng._views()[4][np.ix_(live, live)]
        i, j = np.nonzero(np.triu(sub >= 0, k=1))
        assert np.array_equal(e, np.stack([i, j], axis=1))
        e[:] = -1
        assert np.array_equal(gng.edges, np.stack([i, j], axis=1))


def test_neighbour_rows_are_the_units_edges() -> None:
    """``neighbour_rows(r)`` lists exactly the rows ``edges`` pairs with row ``r``, ascending, through
    growth, edge expiry and unit removal."""
    rng = np.random.default_rng(4)
    gng = GrowingNeuralGas(GNGConfig(max_nodes=40, lambda_steps=15, a_max=10), seed=1)
    assert gng.neighbour_rows(0).size == 0  # (nothing learnt yet)
    pairs = 0
    for k in range(6):
        gng.partial_fit(rng.uniform(0, 1 + k, size=(200, 2)))
        e = gng.edges
        for r in range(gng.n_nodes):
            ref = np.sort(np.concatenate([e[e[:, 0] == r, 1], e[e[:, 1] == r, 0]]))
            assert np.array_equal(gng.neighbour_rows(r), ref)
            pairs += ref.size
    assert pairs > 100


def test_live_units_are_found_again_after_learning() -> None:
    """The live slots (and the buffers' views) are kept between learning steps: ``nodes``,
    ``node_ids`` and ``neighbour_rows`` equal what the buffers give when read afresh, through
    growth and unit removal, and ``nodes`` is handed out as a copy."""
    from pacavatar.learn import _gng_kernels as _k

    rng = np.random.default_rng(5)
    # (GNG-U on a distribution that jumps: units are removed)
    gng = GrowingNeuralGas(GNGConfig(max_nodes=25, lambda_steps=10, a_max=8, utility_k=1.5), seed=2)
    removed = 0
    for k in range(8):
        gng.partial_fit(rng.uniform(0, 0.3, size=(120, 2)) + 0.7 * (k % 2))
        removed += sum(kind == "remove" for kind, _ in gng.drain_events())
        fresh = _k._views.py_func(gng._F, gng._G, gng._I)  # the kernel's slicing, not the kept views
        live = np.flatnonzero(fresh[7] >= 0)
        assert np.array_equal(gng.nodes, fresh[0][:, live].T)
        assert np.array_equal(gng.node_ids, fresh[7][live])
        for r in range(gng.n_nodes):
            joined = fresh[4][live[r], live] >= 0
            joined[r] = False
            assert np.array_equal(gng.neighbour_rows(r), np.flatnonzero(joined))
        got = gng.nodes
        got[:] = -1.0
        assert np.array_equal(gng.nodes, fresh[0][:, live].T)
    assert removed > 0
