"""The simplified spike response model of the paper (section III-C, equations 15-19).

For neuron ``i`` at step ``t``::

    h_i(t)     = gamma h_i(t-1) + h_syn_i(t) + h_ext_i(t) + h_ref_i(t)                 (15)
    p_i(t)     = 1 if h_i(t) >= q else 0                                              (16)
    h_psp_i(t) = 1 if p_i(t) = 1 else gamma_psp h_psp_i(t-1)                          (17)
    h_syn_i(t) = sum_{j != i} w_ji h_psp_j(t-1)                                       (18)
    h_ref_i(t) = -R if p_i(t-1) = 1 else gamma_ref h_ref_i(t-1)                       (19)

Two readings this implementation makes explicit:

* Eq. (19) as printed sets ``h_ref_i(t)`` from ``h_i(t) >= q``, but ``h_i(t)`` itself contains
  ``h_ref_i(t)`` (eq. 15). We read it causally, like eq. (18) reads ``h_psp(t-1)``: the
  refractory term that enters ``h`` at ``t`` was set by the spike at ``t-1``.
* ``h`` is not reset after a spike (eq. 15 has no reset): the refractory term ``-R`` (``R =
  ref_magnitude``, 1 in the paper) pulls ``h`` below threshold and decays with ``gamma_ref``.

Weights are ``w_ji`` from presynaptic ``j`` to postsynaptic ``i``; the dense matrix and the CSR
rows are presynaptic-major (``W[j, i] = w_ji``). Self-connections are dropped (eq. 18: j != i).
With Hebbian learning (``hebbian.py``) a dense network treats every pair of a plastic group pair
as a synapse (initially zero weight is allowed); a sparse network keeps its structure and learns
on its existing synapses only. Neurons have stable integer ids (never reused) and a group
(``hebbian.PERCEPTUAL``, ``hebbian.ACTION``...); the per-neuron arrays (``h``, ``psp``, ``ref``,
spikes, rows and columns of ``weights``) are in ascending id order, so they shift when a neuron
is removed and grow at the end when one is added.

Quick use::

    net = SpikeResponseNetwork(SNNConfig(), n_neurons=3, weights=W)
    spikes = net.run(H_ext)          # (T, 3) bool
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from pacavatar.learn import _snn_kernels as _k
from pacavatar.learn.hebbian import HebbianConfig

__all__ = ["SNNConfig", "SpikeResponseNetwork"]


@dataclass(frozen=True)
class SNNConfig:
    """Parameters of equations (15)-(19). The paper gives no values; these make a neuron with a
    constant external input ``e`` (in units of the threshold) fire regularly for ``e >= 0.2`` and
    at every other step at most.
    """

    gamma: float = 0.8  # eq. (15) discount rate of h, 0 < gamma < 1
    gamma_psp: float = 0.8  # eq. (17) discount rate of the PSP trace, 0 < gamma_psp < 1
    gamma_ref: float = 0.8  # eq. (19) discount rate of the refractory term, 0 < gamma_ref < 1
    q: float = 1.0  # eq. (16) firing threshold
    ref_magnitude: float = 1.0  # eq. (19): a spike sets h_ref to -ref_magnitude (paper: 1)
    flush_below: float = 1e-20  # |state| below this becomes 0 (avoids subnormal floats)

    def __post_init__(self) -> None:
        for name in ("gamma", "gamma_psp", "gamma_ref"):
            v = getattr(self, name)
            if not 0.0 < v < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {v}")
        if self.ref_magnitude < 0.0 or self.flush_below < 0.0:
            raise ValueError("ref_magnitude and flush_below must be >= 0")

    def _params(self, hebbian: HebbianConfig | None) -> np.ndarray:
        p = np.zeros(_k.N_PARAMS)
        p[_k.P_GAMMA] = self.gamma
        p[_k.P_GAMMA_PSP] = self.gamma_psp
        p[_k.P_GAMMA_REF] = self.gamma_ref
        p[_k.P_Q] = self.q
        p[_k.P_REF_MAGNITUDE] = self.ref_magnitude
        p[_k.P_FLUSH] = self.flush_below
        if hebbian is not None:
            p[_k.P_ETA] = hebbian.eta
            p[_k.P_W_MAX] = hebbian.w_max
        return p


class SpikeResponseNetwork:
    """A network of spike response neurons (eqs. 15-19) with optional Hebbian learning.

    ``weights`` is a dense (N, N) array or a scipy sparse matrix (stored CSR, presynaptic rows);
    ``groups`` gives each neuron's group (default 0); ``hebbian`` turns learning on.
    """

    def __init__(
        self,
        config: SNNConfig | None = None,
        n_neurons: int = 0,
        weights: np.ndarray | sp.spmatrix | sp.sparray | None = None,
        groups: np.ndarray | None = None,
        hebbian: HebbianConfig | None = None,
        sparse: bool = False,
    ) -> None:
        self.config = config if config is not None else SNNConfig()
        self.hebbian = hebbian
        self._p = self.config._params(hebbian)  # noqa: SLF001 - the config's packed kernel parameters are for this class
        self._ids = np.arange(n_neurons, dtype=np.int64)
        self._ids_ro: np.ndarray | None = None  # (ids_view)
        self._next_id = n_neurons
        self._groups = (
            np.zeros(n_neurons, dtype=np.int32) if groups is None else np.asarray(groups, dtype=np.int32).copy()
        )
        if self._groups.shape != (n_neurons,):
            raise ValueError("groups must have one entry per neuron")
        self._sparse = bool(sparse or (weights is not None and sp.issparse(weights)))
        self._W = np.zeros((n_neurons, n_neurons))
        self._csr = sp.csr_matrix((n_neurons, n_neurons))
        self._csr_arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._plastic = np.zeros((1, 1), dtype=np.uint8)
        self._alloc_state(n_neurons)
        if weights is not None:
            self.set_weights(weights)
        self._update_plastic()
        self.learning = hebbian is not None
        """Hebbian learning on/off for the next steps (only with a ``hebbian`` config)."""

    # --- structure -----------------------------------------------------------------------
    def _alloc_state(self, n: int) -> None:
        self._h = np.zeros(n)
        self._psp = np.zeros(n)
        self._ref = np.zeros(n)
        self._fired = np.zeros(n, dtype=np.bool_)
        self._S = np.zeros(n)

    def _update_plastic(self) -> None:
        n_groups = int(self._groups.max()) + 1 if self._groups.size else 1
        if self.hebbian is None:
            self._plastic = np.zeros((n_groups, n_groups), dtype=np.uint8)
        else:
            self._plastic = self.hebbian.plastic_matrix(n_groups)

    def _recompute_synaptic_input(self) -> None:
        """S_i = sum_j w_ji psp_j, from scratch (after any change of weights or structure)."""
        if self._sparse:
            self._S = np.asarray(self._csr.T @ self._psp, dtype=np.float64).ravel()
        else:
            self._S = self._W.T @ self._psp

    @property
    def n_neurons(self) -> int:
        return int(self._ids.shape[0])

    @property
    def ids(self) -> np.ndarray:
        """Neuron ids in array order (ascending)."""
        return self._ids.copy()

    @property
    def ids_view(self) -> np.ndarray:
        """``ids`` itself, read-only (no copy; a change of structure replaces it, never writes it)."""
        v = self._ids_ro
        if v is None or v.base is not self._ids:
            v = self._ids_ro = self._ids.view()
            v.flags.writeable = False
        return v

    @property
    def groups(self) -> np.ndarray:
        return self._groups.copy()

    @property
    def is_sparse(self) -> bool:
        return self._sparse

    def index_of(self, neuron_id: int) -> int:
        """Array index of a neuron id (KeyError if there is no such neuron)."""
        k = int(np.searchsorted(self._ids, neuron_id))
        if k >= self._ids.shape[0] or self._ids[k] != neuron_id:
            raise KeyError(neuron_id)
        return k

    def add_neurons(self, n: int = 1, group: int = 0) -> np.ndarray:
        """Append ``n`` resting neurons of ``group`` with no synapses; returns their new ids."""
        if n <= 0:
            return np.zeros(0, dtype=np.int64)
        new_ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        old = self.n_neurons
        self._ids = np.concatenate([self._ids, new_ids])
        self._groups = np.concatenate([self._groups, np.full(n, group, dtype=np.int32)])
        if self._sparse:
            csr = self._csr.tocsr()
            self._csr = sp.csr_matrix(
                (csr.data, csr.indices, np.concatenate([csr.indptr, np.full(n, csr.nnz)])),
                shape=(old + n, old + n),
            )
            self._csr_arrays = None
        else:
            W = np.zeros((old + n, old + n))
            W[:old, :old] = self._W
            self._W = W
        for name in ("_h", "_psp", "_ref", "_S"):
            setattr(self, name, np.concatenate([getattr(self, name), np.zeros(n)]))
        self._fired = np.concatenate([self._fired, np.zeros(n, dtype=np.bool_)])
        self._update_plastic()
        return new_ids

    def add_neuron(self, group: int = 0) -> int:
        """Append one resting neuron; returns its id."""
        return int(self.add_neurons(1, group)[0])

    def remove_neurons(self, neuron_ids: np.ndarray | list[int]) -> None:
        """Remove neurons with their synapses (KeyError for an unknown id)."""
        idx = np.array([self.index_of(int(i)) for i in neuron_ids], dtype=np.int64)
        if idx.size == 0:
            return
        keep = np.ones(self.n_neurons, dtype=np.bool_)
        keep[idx] = False
        self._ids = self._ids[keep]
        self._groups = self._groups[keep]
        if self._sparse:
            self._csr = self._csr.tocsr()[keep][:, keep].tocsr()
            self._csr_arrays = None
        else:
            self._W = np.ascontiguousarray(self._W[np.ix_(keep, keep)])
        for name in ("_h", "_psp", "_ref", "_fired"):
            setattr(self, name, getattr(self, name)[keep].copy())
        self._recompute_synaptic_input()
        self._update_plastic()

    # --- weights -------------------------------------------------------------------------
    @property
    def weights(self) -> np.ndarray:
        """Dense copy of the weights, (N, N), ``[j, i] = w_ji`` (presynaptic row)."""
        if self._sparse:
            return np.asarray(self._csr.toarray())
        return self._W.copy()

    @property
    def weights_view(self) -> np.ndarray:
        """The dense weight matrix itself, read-only (no copy; dense networks only)."""
        if self._sparse:
            raise TypeError("weights_view needs a dense network")
        v = self._W.view()
        v.flags.writeable = False
        return v

    @property
    def weights_csr(self) -> sp.csr_matrix:
        """CSR copy of the weights (presynaptic rows)."""
        return self._csr.copy() if self._sparse else sp.csr_matrix(self._W)

    def set_weights(self, weights: np.ndarray | sp.spmatrix | sp.sparray) -> None:
        """Replace all weights (dense (N, N) or sparse); the diagonal is dropped (eq. 18)."""
        n = self.n_neurons
        if weights.shape != (n, n):
            raise ValueError(f"weights must be ({n}, {n}), got {weights.shape}")
        if self._sparse:
            csr = sp.csr_matrix(weights, dtype=np.float64, copy=True)
            csr.setdiag(0.0)
            csr.eliminate_zeros()
            csr.sort_indices()
            self._csr = csr
            self._csr_arrays = None
        else:
            W = np.array(weights if isinstance(weights, np.ndarray) else weights.toarray(), dtype=np.float64)
            np.fill_diagonal(W, 0.0)
            self._W = np.ascontiguousarray(W)
        self._recompute_synaptic_input()

    def inherit_synapses(self, neuron_id: int, from_ids: np.ndarray | list[int]) -> None:
        """Give a neuron the mean of other neurons' synapses, both ways: ``w_{n,i}`` = mean over
        ``j`` in ``from_ids`` of ``w_{j,i}`` and ``w_{i,n}`` = mean of ``w_{i,j}`` (dense networks;
        the self-connection stays 0, so do synapses between the sources and the neuron). The
        platform uses it for a GNG unit inserted between units ``l`` and ``m`` (eq. 10): its
        neuron starts with their association as its reference vector starts between theirs."""
        self.inherit_synapses_of([(neuron_id, from_ids)])

    def inherit_synapses_of(self, pairs: Sequence[tuple[int, np.ndarray | Sequence[int]]]) -> None:
        """``inherit_synapses(neuron_id, from_ids)`` for each pair in turn (each reads the weights
        the earlier ones left), the synaptic input recomputed once after the last (it depends on
        the final weights only): the neurons of the units one GNG batch inserted."""
        if self._sparse:
            raise TypeError("inherit_synapses needs a dense network")
        W = self._W
        changed = False
        for neuron_id, from_ids in pairs:
            n = self.index_of(int(neuron_id))
            src = np.array([self.index_of(int(i)) for i in from_ids if int(i) != int(neuron_id)], dtype=np.int64)
            if src.size == 0:
                continue
            row = W[src].mean(axis=0)
            col = W[:, src].mean(axis=1)
            W[n] = row
            W[:, n] = col
            W[n, n] = 0.0
            W[n, src] = 0.0
            W[src, n] = 0.0
            changed = True
        if changed:
            self._recompute_synaptic_input()

    def weight_block(self, pre_index: np.ndarray, post_index: np.ndarray) -> np.ndarray:
        """Dense weights between array indices: rows ``pre_index``, columns ``post_index``."""
        if self._sparse:
            return np.asarray(self._csr[pre_index][:, post_index].toarray())
        return np.asarray(self._W[np.ix_(pre_index, post_index)])

    def submatrix(self, pre_ids: np.ndarray, post_ids: np.ndarray) -> np.ndarray:
        """Dense weights from the neurons ``pre_ids`` (rows) to ``post_ids`` (columns)."""
        r = np.array([self.index_of(int(i)) for i in pre_ids], dtype=np.int64)
        c = np.array([self.index_of(int(i)) for i in post_ids], dtype=np.int64)
        if self._sparse:
            return np.asarray(self._csr[r][:, c].toarray())
        return np.asarray(self._W[np.ix_(r, c)])

    # --- state ---------------------------------------------------------------------------
    @property
    def h(self) -> np.ndarray:
        """Internal states h_i(t) of the last step (eq. 15)."""
        return self._h.copy()

    @property
    def psp(self) -> np.ndarray:
        """PSP traces h_psp_i(t) of the last step (eq. 17)."""
        return self._psp.copy()

    @property
    def ref(self) -> np.ndarray:
        """Refractory terms h_ref_i(t) that entered the last step (eq. 19)."""
        return self._ref.copy()

    @property
    def last_spikes(self) -> np.ndarray:
        """Spikes p_i(t) of the last step (eq. 16), bool."""
        return self._fired.copy()

    def reset_state(self) -> None:
        """All neurons at rest (h = psp = ref = 0, no spike); weights are kept."""
        self._alloc_state(self.n_neurons)

    # --- dynamics ------------------------------------------------------------------------
    def run(self, H_ext: np.ndarray) -> np.ndarray:
        """Run ``T`` steps with external inputs ``H_ext`` (T, N); returns spikes (T, N) bool."""
        H = np.ascontiguousarray(H_ext, dtype=np.float64)
        if H.ndim != 2 or H.shape[1] != self.n_neurons:
            raise ValueError(f"H_ext must be (T, {self.n_neurons}), got {H.shape}")
        out = np.zeros(H.shape, dtype=np.bool_)
        learn = self.hebbian is not None and self.learning
        if self._sparse:
            if self._csr_arrays is None:
                csr = self._csr
                csr.sum_duplicates()
                self._csr_arrays = (
                    csr.indptr.astype(np.int64),
                    csr.indices.astype(np.int64),
                    csr.data,  # the kernel's Hebbian updates write into the matrix itself
                )
            indptr, indices, data = self._csr_arrays
            _k.run_csr(
                H, self._h, self._psp, self._ref, self._fired, self._S,
                indptr, indices, data, self._groups, self._plastic, learn, self._p, out,
            )  # fmt: skip
        else:
            _k.run_dense(
                H, self._h, self._psp, self._ref, self._fired, self._S,
                self._W, self._groups, self._plastic, learn, self._p, out,
            )  # fmt: skip
        return out

    def dense_kernel_state(self) -> tuple[np.ndarray, ...]:
        """``(h, psp, ref, fired, S, W, groups, plastic, params)``: the arrays one dense step
        (``_snn_kernels._dense_step``) reads and writes in place, for a caller that fuses the step
        into its own kernel (``learn/platform.py``). Valid until the structure changes."""
        if self._sparse:
            raise TypeError("dense_kernel_state needs a dense network")
        return self._h, self._psp, self._ref, self._fired, self._S, self._W, self._groups, self._plastic, self._p

    def step(self, h_ext: np.ndarray) -> np.ndarray:
        """One step with external input ``h_ext`` (N,); returns this step's spikes (N,) bool."""
        return np.asarray(self.run(np.asarray(h_ext, dtype=np.float64).reshape(1, -1))[0])

    # --- state as plain data (the model folder, nodes/model_store.py) ---------------------
    def state_dict(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(meta, arrays)``: everything ``from_state`` needs to continue bit for bit (ids,
        groups, weights, h, psp, ref, last spikes, the synaptic input sums). Copies."""
        meta: dict[str, Any] = {
            "next_id": int(self._next_id),
            "sparse": bool(self._sparse),
            "learning": bool(self.learning),
        }
        arrays: dict[str, np.ndarray] = {
            "ids": self._ids.copy(),
            "groups": self._groups.copy(),
            "h": self._h.copy(),
            "psp": self._psp.copy(),
            "ref": self._ref.copy(),
            "fired": self._fired.copy(),
            "S": self._S.copy(),
        }
        if self._sparse:
            csr = self._csr.tocsr()
            arrays.update(
                w_data=csr.data.copy(), w_indices=csr.indices.astype(np.int64), w_indptr=csr.indptr.astype(np.int64)
            )
        else:
            arrays["W"] = self._W.copy()
        return meta, arrays

    @classmethod
    def from_state(
        cls,
        meta: dict[str, Any],
        arrays: dict[str, np.ndarray],
        config: SNNConfig | None = None,
        hebbian: HebbianConfig | None = None,
    ) -> SpikeResponseNetwork:
        """The network ``state_dict`` described, with these parameters (ValueError if the arrays
        do not fit together)."""
        net = cls(config, hebbian=hebbian, sparse=bool(meta["sparse"]))
        ids = np.array(arrays["ids"], dtype=np.int64)
        n = ids.shape[0]
        if np.any(np.diff(ids) <= 0) or (n and int(meta["next_id"]) <= int(ids[-1])):
            raise ValueError("SNN neuron ids must ascend and stay below next_id")
        state = {k: np.array(arrays[k], dtype=np.float64) for k in ("h", "psp", "ref", "S")}
        fired = np.array(arrays["fired"], dtype=np.bool_)
        groups = np.array(arrays["groups"], dtype=np.int32)
        if any(v.shape != (n,) for v in (*state.values(), fired, groups)):
            raise ValueError("SNN per-neuron arrays do not match the number of neurons")
        net._ids, net._next_id, net._groups = ids, int(meta["next_id"]), groups
        if net._sparse:
            data = np.array(arrays["w_data"], dtype=np.float64)
            net._csr = sp.csr_matrix((data, arrays["w_indices"], arrays["w_indptr"]), shape=(n, n))
            net._csr_arrays = None
        else:
            W = np.ascontiguousarray(arrays["W"], dtype=np.float64)
            if W.shape != (n, n):
                raise ValueError("SNN weight matrix does not match the number of neurons")
            net._W = W.copy()
        net._h, net._psp, net._ref, net._S = state["h"], state["psp"], state["ref"], state["S"]
        net._fired = fired
        net._update_plastic()
        net.learning = bool(meta["learning"]) and hebbian is not None
        return net
