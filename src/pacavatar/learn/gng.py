"""Growing neural gas: the paper's algorithm (section III-B, steps 0-10, eqs. 2-14), Fritzke's
original (1995) and GNG-U (Fritzke 1997) as options of one implementation.

Quick use::

    gng = GrowingNeuralGas(GNGConfig(max_nodes=100), seed=0)
    gng.partial_fit(points)          # (n, d) batch, processed in order, or one (d,) sample
    gng.nodes, gng.edges             # (n_nodes, d) reference vectors, (m, 2) row-index pairs
    for kind, node_id in gng.drain_events(): ...   # ("insert" | "remove", stable node id)

The algorithm, one step per line in ``_gng_kernels._one_step``:

0. two units at the positions of two input samples drawn at random from the first batch
   ("according to p(v)", Fritzke), with no edge;
1. take the next input ``v``;
2. winner ``s1`` and second ``s2`` (eqs. 2-4);
3. connect ``s1``-``s2`` with age 0 (eq. 5);
4. ``E_s1 += d`` (eq. 6) with ``d`` the squared distance (``error="squared"``, Fritzke and the
   paper's text) or the distance (``error="distance"``, the paper's printed formula with eq. 4);
5. move ``s1`` by ``eta1 (v - r_s1)`` (eq. 7) and its neighbours by ``eta2 (v - r_j)`` (eq. 8 as
   Fritzke wrote it: the paper's printed ``(v - r_s1)`` is a typo; ``neighbour_rule="printed"``
   reproduces the print for comparison);
6. age the edges of ``s1`` by one (eq. 9);
7. remove edges older than ``a_max`` and the units this leaves isolated;
8. insert a unit between ``l`` and its neighbour ``m`` of largest error (eqs. 10-13) every
   ``lambda_steps`` inputs (``l`` = the unit of largest error, Fritzke) and/or when the winner's
   error passes ``error_threshold`` (``l`` = the winner, the paper's step 8), up to ``max_nodes``;
9. ``E_i -= beta E_i`` for all units (eq. 14).

``order="fritzke"`` (default) runs step 6 before step 4 and step 3 after step 5, as in
Fritzke (1995): the fresh ``s1``-``s2`` edge then keeps age 0 and ``s2`` is moved only if it was
already a neighbour. ``order="paper"`` keeps the paper's numbering.

GNG-U (``utility_k`` set): each unit also accumulates the utility ``U_s1 += E(s2) - E(s1)``
(the error the network would make without ``s1``), decays it with ``beta`` like the error, and at
each insertion step the unit of least utility is removed when ``E_max / U_min > utility_k``.

Indexing: every unit has a node id, stable for its whole life and never reused; ``node_ids``
gives the ids of the rows of ``nodes``, ``errors`` and ``utilities`` (rows are the live units in
slot order, so a row index can change when units are inserted or removed; node ids do not).
``edges`` holds row indices.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np

from pacavatar.learn import _gng_kernels as _k

__all__ = ["GNGConfig", "GrowingNeuralGas"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GNGConfig:
    """Parameters of a growing neural gas. Distances are in the units of the input space.

    The defaults are Fritzke's (1995) demonstration values with a 200-unit limit.
    """

    max_nodes: int = 200
    eta1: float = 0.05  # eq. (7): winner learning rate
    eta2: float = 0.006  # eq. (8): neighbour learning rate
    a_max: int = 50  # step 7: maximum edge age (in winner selections of an end unit)
    lambda_steps: int | None = 100  # step 8: insert every lambda inputs (None = off)
    error_threshold: float | None = None  # step 8: insert when E_s1 exceeds it (None = off)
    alpha: float = 0.5  # eqs. (11)-(12): error decrease on insertion (the paper's gamma)
    beta: float = 0.0005  # eq. (14): global error decay per input
    error: Literal["squared", "distance"] = "squared"  # eq. (6): what E accumulates
    order: Literal["fritzke", "paper"] = "fritzke"
    neighbour_rule: Literal["fritzke", "printed"] = "fritzke"  # eq. (8)
    new_error: Literal["mean", "winner"] = "mean"  # eq. (13) mean, or Fritzke's E_n = E_l
    utility_k: float | None = None  # GNG-U removal ratio (None = plain GNG)

    def __post_init__(self) -> None:
        if self.max_nodes < 2:
            raise ValueError("max_nodes must be at least 2")
        if self.lambda_steps is None and self.error_threshold is None:
            raise ValueError("set lambda_steps, error_threshold or both")
        if self.lambda_steps is not None and self.lambda_steps < 1:
            raise ValueError("lambda_steps must be >= 1")
        if not (0.0 < self.alpha <= 1.0 and 0.0 <= self.beta < 1.0):
            raise ValueError("need 0 < alpha <= 1 and 0 <= beta < 1")
        if self.a_max < 1:
            raise ValueError("a_max must be >= 1")
        for name, allowed in (
            ("error", ("squared", "distance")),
            ("order", ("fritzke", "paper")),
            ("neighbour_rule", ("fritzke", "printed")),
            ("new_error", ("mean", "winner")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}")

    @classmethod
    def paper(cls, error_threshold: float, **overrides: object) -> GNGConfig:
        """The paper's variant: threshold insertion at the winner, paper's step order, eq. (13)."""
        base: dict[str, object] = dict(
            lambda_steps=None, error_threshold=error_threshold, order="paper", new_error="mean"
        )
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    @classmethod
    def fritzke(cls, **overrides: object) -> GNGConfig:
        """Fritzke (1995): insertion every lambda inputs, E_n = E_l, squared error."""
        base: dict[str, object] = dict(error_threshold=None, order="fritzke", new_error="winner", error="squared")
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]

    def _flags(self) -> int:
        flags = 0
        if self.error == "squared":
            flags |= _k.FLAG_SQUARED_ERROR
        if self.order == "paper":
            flags |= _k.FLAG_PAPER_ORDER
        if self.neighbour_rule == "printed":
            flags |= _k.FLAG_PRINTED_NEIGHBOUR_RULE
        if self.new_error == "mean":
            flags |= _k.FLAG_NEW_ERROR_MEAN
        if self.utility_k is not None:
            flags |= _k.FLAG_UTILITY
        return flags


_EVENT_NAMES = {_k.EVENT_INSERT: "insert", _k.EVENT_REMOVE: "remove"}
_VIEWS_PY = cast(Callable[..., tuple[np.ndarray, ...]], _k._views.py_func)  # noqa: SLF001 - the kernel module is this class's private half


class GrowingNeuralGas:
    """A growing neural gas over ``d``-dimensional inputs (``d`` fixed by the first data seen).

    ``seed`` seeds the ``numpy.random.Generator`` that picks the two initial units (step 0);
    everything after that is deterministic given the input order.
    """

    def __init__(self, config: GNGConfig | None = None, seed: int | None = 0) -> None:
        self.config = config if config is not None else GNGConfig()
        # the kernels' gng_u: None compiles the GNG-U removal out of a plain GNG's kernel
        self._gng_u: bool | None = True if self.config.utility_k is not None else None
        self._rng = np.random.default_rng(seed)
        self._F: np.ndarray | None = None
        self._G: np.ndarray | None = None
        self._I: np.ndarray | None = None
        self._pending: list[tuple[str, int]] = []
        self._fast_dim = -1  # input dimension once the two initial units exist
        self._edges_of: tuple[tuple[int, int, int], np.ndarray] | None = None  # (_edge_key, edges)
        self._views_of: tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]] | None = None  # ((F, G, I), views)
        self._live_of: tuple[tuple[int, int, int], np.ndarray] | None = None  # (_edge_key, live slots)

    # --- construction --------------------------------------------------------------------
    def _allocate(self, d: int) -> None:
        c = self.config
        m = c.max_nodes
        n_f, n_g, n_i = _k.layout(d, m)
        F = np.zeros(n_f, dtype=np.float64)
        G = np.full(n_g, -1, dtype=np.int32)
        I = np.zeros(n_i, dtype=np.int64)
        F[_k.F_ERR_SCALE] = 1.0
        F[_k.F_UTIL_SCALE] = 1.0
        F[_k.F_ETA1] = c.eta1
        F[_k.F_ETA2] = c.eta2
        F[_k.F_ALPHA] = c.alpha
        F[_k.F_BETA] = c.beta
        F[_k.F_ERR_THRESHOLD] = np.inf if c.error_threshold is None else c.error_threshold
        F[_k.F_UTILITY_K] = np.inf if c.utility_k is None else c.utility_k
        F[_k.F_HEADER : _k.F_HEADER + d * m] = np.inf  # free slots: +inf reference vectors
        G[2 * m * m :] = 0  # degrees
        I[_k.I_DIM] = d
        I[_k.I_MAX_NODES] = m
        I[_k.I_EVENT_CAP] = _k.event_capacity(m)
        I[_k.I_A_MAX] = c.a_max
        I[_k.I_LAMBDA] = 0 if c.lambda_steps is None else c.lambda_steps
        I[_k.I_FLAGS] = c._flags()  # noqa: SLF001 - the config's packed flags are this class's business
        I[_k.I_HEADER : _k.I_HEADER + m] = -1  # free slots
        self._F, self._G, self._I = F, G, I

    def _place_initial(self, x: np.ndarray) -> None:
        """Step 0: one of the two initial units at ``x`` (an input sample)."""
        I = self._I
        assert I is not None
        slot = int(I[_k.I_N_ALIVE])
        self._views()[0][:, slot] = x
        node_id = int(I[_k.I_NEXT_ID])
        I[_k.I_HEADER + slot] = node_id
        I[_k.I_NEXT_ID] += 1
        I[_k.I_N_ALIVE] += 1
        I[_k.I_HI] = slot + 1
        self._pending.append(("insert", node_id))

    def _views(self) -> tuple[np.ndarray, ...]:
        F, G, I = self._F, self._G, self._I
        assert F is not None and G is not None and I is not None
        # the kernels' own slicing, run as plain numpy (``py_func``): the same views, without a
        # compiled call per property read (measured: ~20 us of dispatch, 600 reads a session);
        # views of the three buffers, made again only when a buffer is replaced (never written)
        v = self._views_of
        if v is None or v[0][0] is not F or v[0][1] is not G or v[0][2] is not I:
            v = self._views_of = ((F, G, I), _VIEWS_PY(F, G, I))
        return v[1]

    @property
    def dim(self) -> int | None:
        """Input dimension, or None before the first data."""
        return None if self._I is None else int(self._I[_k.I_DIM])

    # --- learning ------------------------------------------------------------------------
    def partial_fit(self, X: np.ndarray) -> GrowingNeuralGas:
        """Learn from one sample ``(d,)`` or a batch ``(n, d)``, in order (one kernel call).

        Raises ValueError at a non-finite sample (the samples before it are learnt).
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            if self._fast_dim == X.shape[0] and X.flags.c_contiguous:
                # per-sample fast path: one small numba entry point
                if _k.fit_one(X, self._F, self._G, self._I, self._gng_u) == 0:
                    self._after_stop(X[None, :], 0)  # drains the event buffer, or raises
                    if _k.fit_one(X, self._F, self._G, self._I, self._gng_u) == 0:
                        raise RuntimeError("GNG kernel refused a sample with an empty event buffer")
                return self
            X = X.reshape(1, -1)
        if X.ndim != 2:
            raise ValueError(f"expected (d,) or (n, d) samples, got shape {X.shape}")
        if not X.flags.c_contiguous:
            X = np.ascontiguousarray(X)
        if self._I is None:
            if X.shape[0] == 0:
                return self
            self._allocate(X.shape[1])
        elif X.shape[1] != self._I[_k.I_DIM]:
            raise ValueError(f"expected {self._I[_k.I_DIM]}-dimensional samples, got {X.shape[1]}")
        X = self._initialise_from(X)
        assert self._I is not None  # allocated above
        if self._I[_k.I_N_ALIVE] >= 2:
            self._fast_dim = int(self._I[_k.I_DIM])
        done = 0
        while done < X.shape[0]:
            n = int(_k.fit_batch(X[done:], self._F, self._G, self._I, self._gng_u))
            done += n
            if done < X.shape[0]:
                done += self._after_stop(X, done)
        return self

    def _initialise_from(self, X: np.ndarray) -> np.ndarray:
        """Step 0 with the first samples; returns the samples left to learn from."""
        I = self._I
        assert I is not None
        need = 2 - int(I[_k.I_N_ALIVE])
        if need <= 0 or X.shape[0] == 0:
            return X
        bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
        pool = int(bad[0]) if bad.size else X.shape[0]  # the finite samples before any other
        if pool == 0:
            raise ValueError(f"non-finite sample at index 0: {X[0]}")
        if need == 2 and pool >= 2:
            a, b = self._rng.choice(pool, size=2, replace=False)
            self._place_initial(X[a])
            self._place_initial(X[b])
            return X
        # a batch of one usable sample (or the second initial sample): it only places a unit
        self._place_initial(X[0])
        return X[1:]

    def _after_stop(self, X: np.ndarray, done: int) -> int:
        """Handle an early stop of the kernel at sample ``done``: drain the event buffer (the
        caller then resumes at ``done``) or raise for a non-finite sample. Returns 0."""
        assert self._I is not None
        reason = int(self._I[_k.I_STOP])
        if reason == _k.STOP_EVENTS_FULL:
            self._collect_events()
            return 0
        if reason == _k.STOP_NONFINITE:
            raise ValueError(f"non-finite sample at index {done}: {X[done]}")
        raise RuntimeError(f"GNG kernel stopped for unknown reason {reason}")

    def fit(self, X: np.ndarray, epochs: int = 1) -> GrowingNeuralGas:
        """Learn from the rows of ``X`` ``epochs`` times, in order."""
        for _ in range(epochs):
            self.partial_fit(X)
        return self

    # --- events --------------------------------------------------------------------------
    def _collect_events(self) -> None:
        if self._I is None:
            return
        I = self._I
        n = int(I[_k.I_N_EVENTS])
        if n:
            m = int(I[_k.I_MAX_NODES])
            ev = I[_k.I_HEADER + m : _k.I_HEADER + m + 2 * n].reshape(n, 2)
            self._pending.extend((_EVENT_NAMES[int(k)], int(i)) for k, i in ev)
            I[_k.I_N_EVENTS] = 0

    def drain_events(self) -> list[tuple[str, int]]:
        """Node insertions and removals since the last call, in order: ("insert"|"remove", id)."""
        self._collect_events()
        out, self._pending = self._pending, []
        return out

    # --- state ---------------------------------------------------------------------------
    def _live_slots(self) -> np.ndarray:
        """The live units' slots, ascending (read-only; found again only after the network learnt,
        as ``edges``: ``refresh`` of the platform, the graph and the inheritance read them between
        two batches)."""
        if self._I is None:
            return np.zeros(0, dtype=np.int64)
        key = self._edge_key()
        if self._live_of is None or self._live_of[0] != key:
            live = np.flatnonzero(self._views()[7] >= 0)
            live.flags.writeable = False
            self._live_of = (key, live)
        return self._live_of[1]

    @property
    def n_nodes(self) -> int:
        return 0 if self._I is None else int(self._I[_k.I_N_ALIVE])

    @property
    def n_samples_seen(self) -> int:
        """Inputs learnt so far (steps 1-9 run), not counting the two initial samples."""
        return 0 if self._I is None else int(self._I[_k.I_STEP])

    @property
    def nodes(self) -> np.ndarray:
        """Reference vectors of the live units, (n_nodes, d) float64 (a copy)."""
        if self._I is None:
            return np.zeros((0, 0))
        posT = self._views()[0]
        return np.ascontiguousarray(posT[:, self._live_slots()].T)

    @property
    def node_ids(self) -> np.ndarray:
        """Stable node ids of the rows of ``nodes``, (n_nodes,) int64."""
        if self._I is None:
            return np.zeros(0, dtype=np.int64)
        ids = self._views()[7]
        return np.asarray(ids[self._live_slots()].copy())

    def _edge_key(self) -> tuple[int, int, int]:
        """What changes whenever the edges can: edges and units change only within a learning step
        (counted), a unit is placed only with a new id, and a removal lowers the live count."""
        I = self._I
        assert I is not None
        return int(I[_k.I_STEP]), int(I[_k.I_NEXT_ID]), int(I[_k.I_N_ALIVE])

    @property
    def edges(self) -> np.ndarray:
        """Edges as pairs of row indices into ``nodes``, (m, 2) int64, each pair once (i < j)
        (a copy; the pairs are found again only after the network learnt: the display's graph
        and the SNN's inheritance read them several times between two batches)."""
        if self._I is None:
            return np.zeros((0, 2), dtype=np.int64)
        key = self._edge_key()
        if self._edges_of is None or self._edges_of[0] != key:
            v = self._views()
            alive = v[7] >= 0
            row = np.cumsum(alive) - 1  # a live slot's row in ``nodes`` (rows follow the slots' order)
            deg = v[6]
            k = int(deg.max()) if deg.size else 0
            listed = np.arange(k) < deg[:, None]  # the adjacency lists' entries (each edge twice)
            si = np.nonzero(listed)[0]
            sj = v[5][:, :k][listed].astype(np.int64)
            keep = (si < sj) & alive[si] & alive[sj]
            ri, rj = row[si[keep]], row[sj[keep]]
            order = np.lexsort((rj, ri))  # pairs in row-major order, as the age matrix's nonzero
            self._edges_of = (key, np.stack([ri[order], rj[order]], axis=1).astype(np.int64))
        return self._edges_of[1].copy()

    def neighbour_rows(self, row: int) -> np.ndarray:
        """Rows of ``nodes`` joined to row ``row`` by an edge, ascending (``edges`` of one unit,
        read from its row of the age matrix without finding every pair)."""
        if self._I is None:
            return np.zeros(0, dtype=np.int64)
        live = self._live_slots()
        joined = self._views()[4][live[row], live] >= 0
        joined[row] = False
        return np.flatnonzero(joined)

    @property
    def edge_ages(self) -> np.ndarray:
        """Ages of ``edges``, (m,) int64."""
        if self._I is None:
            return np.zeros(0, dtype=np.int64)
        live = self._live_slots()
        sub = self._views()[4][np.ix_(live, live)]
        e = self.edges
        return np.asarray(sub[e[:, 0], e[:, 1]].astype(np.int64))

    @property
    def errors(self) -> np.ndarray:
        """Accumulated errors E of the rows of ``nodes`` (decay of eq. 14 applied)."""
        if self._I is None:
            return np.zeros(0)
        assert self._F is not None
        return np.asarray(self._views()[1][self._live_slots()] * self._F[_k.F_ERR_SCALE])

    @property
    def utilities(self) -> np.ndarray:
        """GNG-U utilities U of the rows of ``nodes`` (zeros unless ``utility_k`` is set)."""
        if self._I is None:
            return np.zeros(0)
        assert self._F is not None
        return np.asarray(self._views()[2][self._live_slots()] * self._F[_k.F_UTIL_SCALE])

    def index_of(self, node_id: int) -> int:
        """Row of ``nodes`` holding the unit with this node id (KeyError if it is not live)."""
        rows = np.flatnonzero(self.node_ids == node_id)
        if rows.size == 0:
            raise KeyError(node_id)
        return int(rows[0])

    # --- queries -------------------------------------------------------------------------
    def _check_query(self, X: np.ndarray) -> np.ndarray:
        if self.n_nodes < 2:
            raise RuntimeError("the network has fewer than two units; fit it first")
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X.reshape(1, -1)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"expected samples of dimension {self.dim}, got shape {X.shape}")
        return X

    def nearest(self, X: np.ndarray, k: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the ``k`` nearest units to each sample and their distances, nearest first.

        Returns ``(rows (n, k) int64, distances (n, k) float64)``.
        """
        X = self._check_query(X)
        nodes = self.nodes
        k = min(k, nodes.shape[0])
        n = X.shape[0]
        rows = np.empty((n, k), dtype=np.int64)
        dists = np.empty((n, k))
        chunk = max(1, (1 << 20) // max(1, nodes.size))
        for a in range(0, n, chunk):
            diff = X[a : a + chunk, None, :] - nodes[None, :, :]
            d2 = np.einsum("nmd,nmd->nm", diff, diff)
            part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < nodes.shape[0] else None
            if part is None:
                part = np.broadcast_to(np.arange(nodes.shape[0]), d2.shape)
            pd = np.take_along_axis(d2, part, axis=1)
            order = np.argsort(pd, axis=1, kind="stable")
            rows[a : a + chunk] = np.take_along_axis(part, order, axis=1)
            dists[a : a + chunk] = np.sqrt(np.take_along_axis(pd, order, axis=1))
        return rows, dists

    def winner(self, x: np.ndarray) -> int:
        """Row of the unit nearest to one sample ``x`` (eq. 2)."""
        return int(self.nearest(np.asarray(x).reshape(1, -1), k=1)[0][0, 0])

    def _two_nearest_slots(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = X.shape[0]
        idx = np.empty((n, 2), dtype=np.int64)
        d2 = np.empty((n, 2))
        _k.nearest_two(X, self._F, self._G, self._I, idx, d2)
        return idx, d2

    def quantization_error(self, X: np.ndarray) -> float:
        """Mean distance of the samples to their nearest unit."""
        X = self._check_query(X)
        _, d2 = self._two_nearest_slots(X)
        return float(np.mean(np.sqrt(d2[:, 0])))

    def topographic_error(self, X: np.ndarray) -> float:
        """Fraction of samples whose two nearest units are not connected by an edge."""
        X = self._check_query(X)
        idx, _ = self._two_nearest_slots(X)
        age = self._views()[4]
        return float(np.mean(age[idx[:, 0], idx[:, 1]] < 0))

    # --- persistence ---------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the complete state (config, buffers, generator state) to an ``.npz`` file."""
        meta, arrays = self.state_dict()
        payload: dict[str, Any] = {"meta": np.array(json.dumps(meta)), **arrays}  # savez's keywords, in this order
        np.savez(Path(path), **payload)

    @classmethod
    def load(cls, path: str | Path) -> GrowingNeuralGas:
        """Read a network written by ``save``; learning continues exactly where it stopped."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return cls.from_state(meta, {k: z[k] for k in ("F", "G", "I") if k in z})

    # --- state as plain data (the model folder, nodes/model_store.py) ---------------------
    def state_dict(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(meta, arrays)``: JSON-able metadata (config, generator state, undrained events) and
        the kernel's three buffers (``F``, ``G``, ``I``; none before the first data). Copies."""
        self._collect_events()
        meta = {
            "config": dataclasses.asdict(self.config),
            "rng": self._rng.bit_generator.state,
            "pending": [[k, i] for k, i in self._pending],
        }
        arrays: dict[str, np.ndarray] = {}
        if self._F is not None and self._G is not None and self._I is not None:
            arrays = {"F": self._F.copy(), "G": self._G.copy(), "I": self._I.copy()}
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> GrowingNeuralGas:
        """The network ``state_dict`` described; learning continues exactly where it stopped.

        Raises ValueError (or KeyError/TypeError) when the data do not fit together."""
        gng = cls(GNGConfig(**meta["config"]), seed=None)
        gng._rng.bit_generator.state = meta["rng"]
        gng._pending = [(str(k), int(i)) for k, i in meta["pending"]]
        if "F" in arrays:
            F = np.array(arrays["F"], dtype=np.float64)
            G = np.array(arrays["G"], dtype=np.int32)
            I = np.array(arrays["I"], dtype=np.int64)
            d, m = int(I[_k.I_DIM]), int(I[_k.I_MAX_NODES])
            if m != gng.config.max_nodes or (F.size, G.size, I.size) != _k.layout(d, m):
                raise ValueError("GNG buffers do not match its configuration")
            gng._F, gng._G, gng._I = F, G, I
            if I[_k.I_N_ALIVE] >= 2:
                gng._fast_dim = d
        return gng
