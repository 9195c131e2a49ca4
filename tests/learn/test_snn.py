"""The spike response network against a plain numpy transcription of eqs. (15)-(19) and (H1)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from pacavatar.learn.hebbian import ACTION, PERCEPTUAL, HebbianConfig
from pacavatar.learn.snn import SNNConfig, SpikeResponseNetwork


def _flush(x: np.ndarray, eps: float) -> np.ndarray:
    return np.where(np.abs(x) < eps, 0.0, x)


def reference_run(
    cfg: SNNConfig,
    W: np.ndarray,
    H: np.ndarray,
    hebbian: HebbianConfig | None = None,
    groups: np.ndarray | None = None,
    synapses: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Equations (15)-(19) and the outstar rule, one line each, dense numpy, O(N^2) per step.

    ``synapses`` (bool N x N) restricts learning to existing synapses (the sparse network's
    fixed structure); by default every pair of a plastic group pair is a synapse.
    """
    T, N = H.shape
    W = W.astype(np.float64).copy()
    np.fill_diagonal(W, 0.0)
    groups = np.zeros(N, dtype=np.int64) if groups is None else groups
    plastic = None if hebbian is None else hebbian.plastic_matrix(int(groups.max()) + 1)
    eps = cfg.flush_below
    h = np.zeros(N)
    psp = np.zeros(N)
    ref = np.zeros(N)
    fired = np.zeros(N, dtype=bool)
    spikes = np.zeros((T, N), dtype=bool)
    for t in range(T):
        ref = _flush(np.where(fired, -cfg.ref_magnitude, cfg.gamma_ref * ref), eps)  # (19)
        syn = W.T @ psp  # (18), psp(t-1)
        h = _flush(cfg.gamma * h + syn + H[t] + ref, eps)  # (15)
        p = h >= cfg.q  # (16)
        psp = _flush(np.where(p, 1.0, cfg.gamma_psp * psp), eps)  # (17)
        if hebbian is not None:
            for j in np.flatnonzero(p):
                mask = plastic[groups[j], groups].astype(bool)
                mask[j] = False
                if synapses is not None:
                    mask &= synapses[j]
                dw = hebbian.eta * (hebbian.w_max * psp[mask] - W[j, mask])  # (H1)
                W[j, mask] = _flush(W[j, mask] + dw, eps)
        fired = p
        spikes[t] = p
    return spikes, W, {"h": h, "psp": psp, "ref": ref}


def _random_problem(n: int, T: int, density: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    W = rng.uniform(-0.3, 0.6, size=(n, n)) * (rng.random((n, n)) < density)
    H = rng.uniform(0.0, 0.5, size=(T, n)) * (rng.random((T, n)) < 0.3)
    return W, H


@pytest.mark.parametrize("sparse", [False, True])
def test_numba_kernel_gives_the_reference_spikes(sparse: bool) -> None:
    cfg = SNNConfig()
    W, H = _random_problem(60, 400, 0.2, seed=1)
    ref_spikes, _, ref_state = reference_run(cfg, W, H)
    net = SpikeResponseNetwork(cfg, n_neurons=60, weights=sp.csr_matrix(W) if sparse else W)
    assert net.is_sparse == sparse
    spikes = net.run(H)
    assert ref_spikes.sum() > 500  # the network is active: the comparison means something
    np.testing.assert_array_equal(spikes, ref_spikes)
    np.testing.assert_allclose(net.h, ref_state["h"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(net.psp, ref_state["psp"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(net.ref, ref_state["ref"], rtol=1e-12, atol=0)


@pytest.mark.parametrize("sparse", [False, True])
def test_hebbian_kernel_gives_the_reference_spikes_and_weights(sparse: bool) -> None:
    cfg = SNNConfig()
    hebb = HebbianConfig(eta=0.1, w_max=0.5)
    W, H = _random_problem(40, 300, 0.5, seed=2)
    W = np.abs(W)
    groups = np.array([PERCEPTUAL] * 20 + [ACTION] * 20)
    ref_spikes, ref_W, _ = reference_run(cfg, W, H, hebb, groups, (W != 0) if sparse else None)
    net = SpikeResponseNetwork(
        cfg, n_neurons=40, weights=sp.csr_matrix(W) if sparse else W, groups=groups, hebbian=hebb
    )
    spikes = net.run(H)
    np.testing.assert_array_equal(spikes, ref_spikes)
    np.testing.assert_allclose(net.weights, ref_W, rtol=1e-9, atol=1e-12)
    # within-group synapses are not plastic: they keep their initial values
    np.fill_diagonal(W, 0.0)
    np.testing.assert_array_equal(net.weights[:20, :20], W[:20, :20])
    assert not np.allclose(net.weights[:20, 20:], W[:20, 20:])


def test_step_by_step_equals_run() -> None:
    W, H = _random_problem(30, 200, 0.3, seed=3)
    a = SpikeResponseNetwork(n_neurons=30, weights=W)
    b = SpikeResponseNetwork(n_neurons=30, weights=W)
    batch = a.run(H)
    single = np.stack([b.step(H[t]) for t in range(H.shape[0])])
    np.testing.assert_array_equal(batch, single)


def test_single_neuron_follows_the_equations_by_hand() -> None:
    cfg = SNNConfig(gamma=0.5, gamma_psp=0.5, gamma_ref=0.5, q=1.0, ref_magnitude=1.0)
    net = SpikeResponseNetwork(cfg, n_neurons=1)
    # t=0: h = 0 + 1.2 = 1.2 >= 1 -> spike; psp = 1
    assert net.step(np.array([1.2]))[0]
    assert net.h[0] == pytest.approx(1.2) and net.psp[0] == 1.0
    # t=1: ref = -1 (spike at t-1); h = 0.5 * 1.2 + 0.6 - 1 = 0.2: no spike, no reset of h
    assert not net.step(np.array([0.6]))[0]
    assert net.ref[0] == -1.0 and net.h[0] == pytest.approx(0.2) and net.psp[0] == 0.5
    # t=2: ref = -0.5; h = 0.1 + 0.6 - 0.5 = 0.2
    assert not net.step(np.array([0.6]))[0]
    assert net.ref[0] == -0.5 and net.h[0] == pytest.approx(0.2)
    # t=3: ref = -0.25; h = 0.1 + 1.2 - 0.25 = 1.05 -> spike
    assert net.step(np.array([1.2]))[0]


def test_synaptic_input_uses_the_previous_psp_and_excludes_self() -> None:
    cfg = SNNConfig(gamma=0.5, gamma_psp=0.5, gamma_ref=0.5)
    W = np.array([[5.0, 0.7], [0.0, 0.0]])  # the self-weight 5.0 must be ignored (eq. 18)
    net = SpikeResponseNetwork(cfg, n_neurons=2, weights=W)
    assert net.weights[0, 0] == 0.0
    s0 = net.step(np.array([1.0, 0.0]))
    assert s0.tolist() == [True, False]
    # t=1: h_1 = 0.7 * psp_0(0) = 0.7; neuron 0 gets nothing from itself: h_0 = 0.5 - 1
    net.step(np.array([0.0, 0.0]))
    assert net.h[1] == pytest.approx(0.7)
    assert net.h[0] == pytest.approx(-0.5)


def test_traces_are_flushed_to_zero_instead_of_becoming_subnormal() -> None:
    cfg = SNNConfig(gamma=0.9, gamma_psp=0.9, gamma_ref=0.9, flush_below=1e-20)
    W = np.array([[0.0, 0.1], [0.1, 0.0]])
    net = SpikeResponseNetwork(cfg, n_neurons=2, weights=W)
    H = np.zeros((2000, 2))
    H[0] = 2.0
    net.run(H)
    # 0.9^2000 ~ 1e-92 would be far below 1e-20 (and 0.9^7000 subnormal): all exactly zero now
    for state in (net.h, net.psp, net.ref, net._S):
        assert np.all(state == 0.0)
    # and on the way down no value ever sits between 0 and the flush level
    net2 = SpikeResponseNetwork(cfg, n_neurons=2, weights=W)
    net2.step(np.array([2.0, 2.0]))
    for _ in range(600):
        net2.step(np.zeros(2))
        for state in (net2.h, net2.psp, net2.ref):
            nz = np.abs(state[state != 0.0])
            assert np.all(nz >= 1e-20)


def test_without_flush_the_traces_would_go_subnormal() -> None:
    # guards the test above: with flushing off, the same run leaves subnormal values
    cfg = SNNConfig(gamma=0.9, gamma_psp=0.9, gamma_ref=0.9, flush_below=0.0)
    net = SpikeResponseNetwork(cfg, n_neurons=1)
    net.step(np.array([2.0]))
    for _ in range(6900):
        net.step(np.zeros(1))
    tiny = np.finfo(np.float64).tiny
    assert 0.0 < net.psp[0] < tiny


def test_neurons_added_and_removed_keep_ids_and_weights() -> None:
    net = SpikeResponseNetwork(n_neurons=3, weights=np.arange(9.0).reshape(3, 3))
    new = net.add_neurons(2, group=ACTION)
    assert new.tolist() == [3, 4]
    assert net.groups.tolist() == [0, 0, 0, 1, 1]
    assert net.weights.shape == (5, 5) and np.all(net.weights[3:] == 0)
    net.remove_neurons([1])
    assert net.ids.tolist() == [0, 2, 3, 4]
    w = net.weights
    assert w[0, 1] == 2.0 and w[1, 0] == 6.0  # w_02 and w_20 of the original matrix
    assert net.index_of(3) == 2
    with pytest.raises(KeyError):
        net.index_of(1)
    assert net.add_neuron() == 5  # ids are never reused


def test_removing_a_neuron_removes_its_influence() -> None:
    W = np.zeros((3, 3))
    W[0, 2] = 2.0  # neuron 0 drives neuron 2
    net = SpikeResponseNetwork(n_neurons=3, weights=W)
    net.step(np.array([1.5, 0.0, 0.0]))
    net.remove_neurons([0])
    net.step(np.zeros(2))
    assert net.h.tolist() == [0.0, 0.0]


def test_sparse_add_remove() -> None:
    W = sp.random(6, 6, density=0.5, random_state=1, format="csr")
    net = SpikeResponseNetwork(n_neurons=6, weights=W)
    net.add_neurons(1)
    net.remove_neurons([2])
    dense = W.toarray()
    np.fill_diagonal(dense, 0)
    keep = [0, 1, 3, 4, 5]
    np.testing.assert_allclose(net.weights[:5, :5], dense[np.ix_(keep, keep)])
    assert net.run(np.ones((3, 6))).shape == (3, 6)


def test_bad_shapes_are_rejected() -> None:
    net = SpikeResponseNetwork(n_neurons=3)
    with pytest.raises(ValueError):
        net.run(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        net.set_weights(np.zeros((2, 2)))
    with pytest.raises(ValueError):
        SNNConfig(gamma=1.0)
