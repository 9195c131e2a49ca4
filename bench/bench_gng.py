"""Growing neural gas benchmark: pacavatar's numba GNG next to MDP 3.6 and minigng, same data.

    .venv/bin/python bench/bench_gng.py [--quick] [--samples N]

Datasets (seeded): 2-D uniform square, 2-D ring, 3-D sphere surface, 16-D Gaussian mixture;
100,000 training samples each (10,000 with --quick) and 10,000 held-out samples. Parameters as
Fritzke (1995): at most 200 nodes, eta1 0.05, eta2 0.006, a_max 50, lambda 100, alpha 0.5,
beta 0.0005. Quality, computed here for every implementation by the same code: quantisation
error (mean distance of held-out samples to the nearest node) and topographic error (fraction of
held-out samples whose two nearest nodes are not connected).

Peers run in their own venvs (``bash bench/setup_peers_learn.sh``) through subprocesses that
re-enter this file with ``--peer``; rates are samples per second of *process CPU time* (the
machine is shared, so wall time would measure the neighbours), one single-threaded run each.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
VENVS = HERE / ".venvs"
OUT = HERE / "out"
PARAMS = dict(max_nodes=200, eta1=0.05, eta2=0.006, a_max=50, lambda_steps=100, alpha=0.5, beta=0.0005)
N_TEST = 10_000


def make_datasets(n: int, seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (train (n, d), test (N_TEST, d)), all from one seeded generator."""
    rng = np.random.default_rng(seed)

    def uniform2d(m: int) -> np.ndarray:
        return rng.random((m, 2))

    def ring2d(m: int) -> np.ndarray:
        r = np.sqrt(rng.uniform(0.35**2, 0.5**2, m))
        a = rng.uniform(0, 2 * np.pi, m)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

    def sphere3d(m: int) -> np.ndarray:
        v = rng.standard_normal((m, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    centres = rng.uniform(-3, 3, (10, 16))

    def gmm16d(m: int) -> np.ndarray:
        return centres[rng.integers(0, 10, m)] + 0.5 * rng.standard_normal((m, 16))

    out = {}
    for name, f in (("2-D uniform", uniform2d), ("2-D ring", ring2d), ("3-D sphere", sphere3d),
                    ("16-D GMM", gmm16d)):  # fmt: skip
        out[name] = (f(n), f(N_TEST))
    return out


def quality(nodes: np.ndarray, edges: np.ndarray, test: np.ndarray) -> tuple[float, float]:
    """(quantisation error, topographic error) of a network on held-out samples."""
    q = np.empty(test.shape[0])
    pairs = np.empty((test.shape[0], 2), dtype=np.int64)
    for a in range(0, test.shape[0], 1000):
        diff = test[a : a + 1000, None, :] - nodes[None, :, :]
        d2 = np.einsum("nmd,nmd->nm", diff, diff)
        two = np.argsort(d2, axis=1)[:, :2]
        pairs[a : a + 1000] = two
        q[a : a + 1000] = np.sqrt(d2[np.arange(two.shape[0]), two[:, 0]])
    n = nodes.shape[0]
    adj = np.zeros((n, n), dtype=bool)
    if len(edges):
        adj[edges[:, 0], edges[:, 1]] = True
        adj[edges[:, 1], edges[:, 0]] = True
    return float(q.mean()), float(np.mean(~adj[pairs[:, 0], pairs[:, 1]]))


# --- peers (run inside their own venvs) ----------------------------------------------------
def _peer_mdp(X: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import mdp

    node = mdp.nodes.GrowingNeuralGasNode(
        start_poss=[start[0], start[1]], eps_b=PARAMS["eta1"], eps_n=PARAMS["eta2"],
        max_age=PARAMS["a_max"], lambda_=PARAMS["lambda_steps"], alpha=PARAMS["alpha"],
        d=1.0 - PARAMS["beta"], max_nodes=PARAMS["max_nodes"],
    )  # fmt: skip
    node.train(X)
    node.stop_training()
    g = node.graph
    index = {id(n): i for i, n in enumerate(g.nodes)}
    nodes = np.array([n.data.pos for n in g.nodes], dtype=np.float64)
    edges = np.array([(index[id(e.head)], index[id(e.tail)]) for e in g.edges], dtype=np.int64)
    return nodes, edges.reshape(-1, 2)


def _peer_minigng(X: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from minigng import MiniGNG

    np.random.seed(0)
    model = MiniGNG(
        n_epochs=1, sigma=PARAMS["lambda_steps"], max_units=PARAMS["max_nodes"],
        eps_b=PARAMS["eta1"], eps_n=PARAMS["eta2"], max_edge_age=PARAMS["a_max"],
        alpha=PARAMS["alpha"], d=1.0 - PARAMS["beta"], shuffle=False,
    )  # fmt: skip
    model.partial_fit(X)
    index = {id(u): i for i, u in enumerate(model.units)}
    nodes = np.array([u.prototype for u in model.units], dtype=np.float64)
    edges = [(index[id(a)], index[id(b)]) for a in model.units for b in a.neighbors
             if index[id(a)] < index[id(b)]]  # fmt: skip
    return nodes, np.array(edges, dtype=np.int64).reshape(-1, 2)


PEERS = {"mdp": ("MDP 3.6 GrowingNeuralGasNode", _peer_mdp), "minigng": ("minigng", _peer_minigng)}


def peer_main(name: str, data: Path, out: Path) -> None:
    with np.load(data) as z:
        X = z["X"]
        start = z["start"]
    t0 = time.process_time()
    nodes, edges = PEERS[name][1](X, start)
    cpu = time.process_time() - t0
    np.savez(out, nodes=nodes, edges=edges, cpu_s=cpu)


def run_peer(name: str, X: np.ndarray, start: np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | str:
    py = VENVS / name / "bin" / "python"
    if not py.exists():
        return "not installed (bash bench/setup_peers_learn.sh)"
    OUT.mkdir(exist_ok=True)
    data = OUT / f"gng_{name}_in.npz"
    res = OUT / f"gng_{name}_out.npz"
    np.savez(data, X=X, start=start)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["OMP_NUM_THREADS"] = env["OPENBLAS_NUM_THREADS"] = "1"
    p = subprocess.run([str(py), __file__, "--peer", name, "--data", str(data), "--out", str(res)],
                       capture_output=True, text=True, env=env, timeout=1800)  # fmt: skip
    if p.returncode != 0:
        return "failed: " + p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "failed"
    with np.load(res) as z:
        return float(z["cpu_s"]), z["nodes"], z["edges"]


# --- pacavatar -----------------------------------------------------------------------------
def run_ours(X: np.ndarray, error: str, per_sample: bool):
    from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas

    cfg = GNGConfig(**PARAMS, error=error)  # type: ignore[arg-type]
    warm = GrowingNeuralGas(cfg, seed=0)  # compile / load the kernel cache outside the timing
    warm.partial_fit(X[:300])
    for x in X[300:310]:
        warm.partial_fit(x)
    gng = GrowingNeuralGas(cfg, seed=0)
    if per_sample:
        gng.partial_fit(X[:2])
        rows = list(X[2:])
        t0 = time.process_time()
        for x in rows:
            gng.partial_fit(x)
        cpu = time.process_time() - t0
    else:
        t0 = time.process_time()
        gng.partial_fit(X)
        cpu = time.process_time() - t0
    return cpu, gng.nodes, gng.edges


def initial_pair(X: np.ndarray) -> np.ndarray:
    """The two samples pacavatar's GNG starts from (seed 0); MDP starts from the same two."""
    a, b = np.random.default_rng(0).choice(X.shape[0], size=2, replace=False)
    return np.stack([X[a], X[b]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10,000 training samples per dataset")
    ap.add_argument("--samples", type=int, default=None)
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--peer", choices=sorted(PEERS), help=argparse.SUPPRESS)
    ap.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer:
        peer_main(args.peer, args.data, args.out)
        return
    n = args.samples or (10_000 if args.quick else 100_000)
    datasets = make_datasets(n)
    rows = []
    for name, (X, test) in datasets.items():
        entries = [
            ("pacavatar batch (E += d^2)", run_ours(X, "squared", False)),
            ("pacavatar batch (E += d)", run_ours(X, "distance", False)),
            ("pacavatar per-sample calls", run_ours(X, "squared", True)),
        ]
        if not args.no_peers:
            for peer in PEERS:
                entries.append((PEERS[peer][0], run_peer(peer, X, initial_pair(X))))
        for impl, r in entries:
            if isinstance(r, str):
                rows.append((name, impl, r, "", "", ""))
                continue
            cpu, nodes, edges = r
            qe, te = quality(nodes, edges, test)
            rows.append((name, impl, f"{X.shape[0] / cpu:,.0f}", f"{qe:.5f}", f"{te:.4f}",
                         str(nodes.shape[0])))  # fmt: skip
        print(f"done: {name}", file=sys.stderr)
    head = ("dataset", "implementation", "samples/s (CPU)", "quant. error", "topo. error", "nodes")
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    print(f"GNG, {n:,} training / {N_TEST:,} held-out samples per dataset; params {json.dumps(PARAMS)}")
    print("rates are per second of process CPU time on a shared machine (noisy)")
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


if __name__ == "__main__":
    main()
