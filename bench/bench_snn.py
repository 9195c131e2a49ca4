"""Spike response network benchmark: pacavatar's numba kernels next to Brian2 2.9.0 (runtime and
C++ standalone), the same model, weights and inputs.

    .venv/bin/python bench/bench_snn.py [--quick] [--no-brian2]

Model: eqs. (15)-(19) of the paper with gamma = gamma_psp = gamma_ref = 0.8, q = 1, R = 1, and
values below 1e-20 flushed to zero; a constant per-neuron bias h_ext_i ~ U(0, 0.25) (seeded) so
that the run is deterministic and both simulators see the same input; weights w_ji ~ U(-1, 1) *
0.3 / sqrt(k) (k = fan-in), dense (no self-connections) or 10 % sparse. With Hebbian learning
(the outstar rule (H1) of ``learn/hebbian.py``, all synapses plastic, eta 0.01, w_max =
0.1 / k, so that learning cannot make the network run away). Activity settles near 1 % of the
neurons per step.

Each pacavatar run is checked against a plain numpy transcription of the equations over its first
steps (same spikes, step by step); Brian2's total spike count is printed next to ours (the model
is deterministic, so equal counts mean Brian2 ran the same network). Rates are steps per second
of CPU time (process CPU for in-process runs, child CPU for Brian2's standalone binary) on a
shared machine: noisy. Brian2 compile time is excluded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
VENVS = HERE / ".venvs"
OUT = HERE / "out"
GAMMA = GAMMA_PSP = GAMMA_REF = 0.8
Q = 1.0
R = 1.0
EPS = 1e-20
ETA = 0.01


def make_model(n: int, density: float, seed: int = 0) -> dict[str, np.ndarray]:
    """Bias (n,), presynaptic-major synapse list (pre, post, w) and w_max, seeded."""
    rng = np.random.default_rng(seed)
    bias = rng.uniform(0.0, 0.25, n)
    if density >= 1.0:
        pre, post = np.nonzero(~np.eye(n, dtype=bool))
        k = n - 1
    else:
        mask = rng.random((n, n)) < density if n <= 2000 else None
        if mask is None:  # large n: draw each row's targets without building n x n booleans
            rows = [np.flatnonzero(rng.random(n) < density) for _ in range(n)]
            pre = np.concatenate([np.full(r.size, i) for i, r in enumerate(rows)])
            post = np.concatenate(rows)
        else:
            pre, post = np.nonzero(mask)
        keep = pre != post
        pre, post = pre[keep], post[keep]
        k = max(1.0, n * density)
    w = rng.uniform(-1.0, 1.0, pre.size) * 0.3 / np.sqrt(k)
    # w_max = 0.1 / k: even with every input at full PSP the learnt drive (0.1 per step) cannot
    # hold a neuron above threshold, so learning cannot make the network run away
    return {"bias": bias, "pre": pre.astype(np.int64), "post": post.astype(np.int64), "w": w,
            "w_max": np.array(0.1 / k)}  # fmt: skip


# --- the plain numpy reference (same equations as tests/learn/test_snn.py) ----------------
def reference_spikes(model: dict[str, np.ndarray], n: int, steps: int, hebbian: bool) -> np.ndarray:
    import scipy.sparse as sp

    W = sp.csr_matrix((model["w"], (model["pre"], model["post"])), shape=(n, n))
    struct = W.copy()
    struct.data[:] = 1.0
    h = np.zeros(n)
    psp = np.zeros(n)
    ref = np.zeros(n)
    fired = np.zeros(n, dtype=bool)
    out = np.zeros((steps, n), dtype=bool)
    w_max = float(model["w_max"])

    def flush(x: np.ndarray) -> np.ndarray:
        return np.where(np.abs(x) < EPS, 0.0, x)

    for t in range(steps):
        ref = flush(np.where(fired, -R, GAMMA_REF * ref))  # (19)
        syn = W.T @ psp  # (18)
        h = flush(GAMMA * h + syn + model["bias"] + ref)  # (15)
        p = h >= Q  # (16)
        psp = flush(np.where(p, 1.0, GAMMA_PSP * psp))  # (17)
        if hebbian and p.any():
            rows = W[p].tocoo()
            pre_idx = np.flatnonzero(p)[rows.row]
            dw = ETA * (w_max * psp[rows.col] - rows.data)  # (H1)
            W = W + sp.csr_matrix((dw, (pre_idx, rows.col)), shape=(n, n))
            W.data = flush(W.data)
        fired = p
        out[t] = p
    return out


# --- pacavatar -----------------------------------------------------------------------------
def run_ours(model, n: int, dense: bool, hebbian: bool, steps: int, check_steps: int):
    import scipy.sparse as sp

    from pacavatar.learn.hebbian import HebbianConfig
    from pacavatar.learn.snn import SNNConfig, SpikeResponseNetwork

    cfg = SNNConfig(gamma=GAMMA, gamma_psp=GAMMA_PSP, gamma_ref=GAMMA_REF, q=Q, ref_magnitude=R,
                    flush_below=EPS)  # fmt: skip
    hcfg = (HebbianConfig(eta=ETA, w_max=float(model["w_max"]), plastic_pairs=((0, 0),))
            if hebbian else None)  # fmt: skip
    W = sp.csr_matrix((model["w"], (model["pre"], model["post"])), shape=(n, n))
    weights = W.toarray() if dense else W

    def build() -> SpikeResponseNetwork:
        return SpikeResponseNetwork(cfg, n_neurons=n, weights=weights, hebbian=hcfg)

    chunk = min(100, steps)
    H = np.ascontiguousarray(np.broadcast_to(model["bias"], (chunk, n)))
    same = None
    if check_steps:
        ref = reference_spikes(model, n, check_steps, hebbian)
        net = build()
        got = np.concatenate([net.run(H[: min(chunk, check_steps - a)])
                              for a in range(0, check_steps, chunk)])  # fmt: skip
        same = bool(np.array_equal(got, ref))
    build().run(H[:2])  # kernel compiled / loaded from cache before timing
    net = build()
    total = 0
    t0 = time.process_time()
    for _ in range(steps // chunk):
        total += int(net.run(H).sum())
    cpu = time.process_time() - t0
    return steps / cpu, total, same


# --- Brian2 (runs inside bench/.venvs/brian2) ------------------------------------------------
def brian2_main(args: argparse.Namespace) -> None:
    import brian2 as b2

    with np.load(args.data) as z:
        model = {k: z[k] for k in z.files}
    n = int(model["bias"].size)
    steps = args.steps
    if args.mode == "standalone":
        build_dir = tempfile.mkdtemp(prefix="brian2_snn_", dir=OUT)
        b2.set_device("cpp_standalone", directory=build_dir, build_on_run=False)
    else:
        b2.prefs.codegen.target = "cython"
    b2.defaultclock.dt = 1 * b2.ms  # one step of the discrete model
    G = b2.NeuronGroup(
        n,
        """h : 1
        psp : 1
        ref : 1
        S : 1
        c : 1
        fired : 1
        nspk : 1
        bias : 1 (constant)""",
        threshold="h >= q",
        reset="psp = 1\nfired = 1\nnspk += 1",
        namespace={"q": Q},
    )
    G.run_regularly(
        """ref = -R * fired + (1 - fired) * gamma_ref * ref
        ref = ref * int(abs(ref) >= eps)
        h = gamma * h + S + bias + ref
        h = h * int(abs(h) >= eps)
        S = gamma_psp * S
        S = S * int(abs(S) >= eps)
        psp = gamma_psp * psp
        c = 1 - psp
        psp = psp * int(abs(psp) >= eps)
        fired = 0""",
        when="start",
    )
    G.namespace.update({"R": R, "gamma": GAMMA, "gamma_psp": GAMMA_PSP, "gamma_ref": GAMMA_REF,
                        "eps": EPS, "eta": ETA, "w_max": float(model["w_max"])})  # fmt: skip
    G.bias = model["bias"]
    if args.hebbian:
        on_pre = """S_post += w * c_pre
        pspnow = psp_post + (1 - psp_post) * int(h_post >= q)
        wnew = w + eta * (w_max * pspnow - w)
        wnew = wnew * int(abs(wnew) >= eps)
        S_post += wnew - w
        w = wnew"""
    else:
        on_pre = "S_post += w * c_pre"
    syn = b2.Synapses(G, G, "w : 1", on_pre=on_pre, namespace=dict(G.namespace, q=Q))
    syn.connect(i=model["pre"], j=model["post"])
    syn.w = model["w"]
    net = b2.Network(G, syn)
    if args.mode == "standalone":
        net.run(steps * b2.ms)
        b2.device.build(directory=build_dir, compile=True, run=False)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        b2.device.run(directory=build_dir, with_output=False)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    else:
        net.run(2 * b2.ms)  # compile (cython, cached) outside the timing
        G.h = 0
        G.psp = 0
        G.ref = 0
        G.S = 0
        G.fired = 0
        G.nspk = 0
        syn.w = model["w"]
        t0 = time.process_time()
        net.run(steps * b2.ms)
        cpu = time.process_time() - t0
    print(json.dumps({"steps_per_s": steps / cpu, "spikes": int(np.sum(G.nspk[:]))}))


def run_brian2(model, mode: str, hebbian: bool, steps: int) -> tuple[float, int] | str:
    py = VENVS / "brian2" / "bin" / "python"
    if not py.exists():
        return "not installed (bash bench/setup_peers_learn.sh brian2)"
    OUT.mkdir(exist_ok=True)
    data = OUT / "snn_brian2_in.npz"
    np.savez(data, **model)
    cmd = [str(py), __file__, "--brian2", "--mode", mode, "--data", str(data),
           "--steps", str(steps)] + (["--hebbian"] if hebbian else [])  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if p.returncode != 0:
        lines = p.stderr.strip().splitlines()
        return "failed: " + (lines[-1][:80] if lines else "?")
    res = json.loads(p.stdout.strip().splitlines()[-1])
    return float(res["steps_per_s"]), int(res["spikes"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1,000 steps, N <= 1,000")
    ap.add_argument("--no-brian2", action="store_true")
    ap.add_argument("--brian2", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", choices=["runtime", "standalone"], help=argparse.SUPPRESS)
    ap.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=10_000, help=argparse.SUPPRESS)
    ap.add_argument("--hebbian", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.brian2:
        brian2_main(args)
        return
    steps = 1_000 if args.quick else 10_000
    configs = [(100, 1.0), (100, 0.1), (1000, 1.0), (1000, 0.1)]
    if not args.quick:
        configs += [(10_000, 1.0), (10_000, 0.1)]
    rows = []
    for n, density in configs:
        model = make_model(n, density)
        label = f"{n:,} {'dense' if density >= 1 else '10 %'}"
        for hebbian in (False, True):
            dense_10k = n >= 10_000 and density >= 1.0
            n_steps = steps // 10 if dense_10k else steps
            check = min(n_steps, 2000 if n <= 100 else 300 if n <= 1000 else 30)
            if dense_10k:
                check = 0  # the reference would need the 10^8 synapses as a scipy matrix
            impl_rows = []
            for kind in ("dense",) if density >= 1.0 else ("CSR",):
                rate, spikes, same = run_ours(model, n, kind == "dense", hebbian, n_steps, check)
                impl_rows.append((f"pacavatar numba ({kind} W)", f"{rate:,.0f}", str(spikes),
                                  {None: "not checked", True: f"yes ({check} steps)",
                                   False: "NO"}[same]))  # fmt: skip
            if not args.no_brian2 and not dense_10k and not (hebbian and n >= 10_000):
                for mode in ("runtime", "standalone"):
                    r = run_brian2(model, mode, hebbian, n_steps)
                    if isinstance(r, str):
                        impl_rows.append((f"Brian2 2.9.0 {mode}", r, "", ""))
                    else:
                        impl_rows.append((f"Brian2 2.9.0 {mode}", f"{r[0]:,.0f}", str(r[1]), ""))
            note = f"{n_steps:,} steps" + (" (10k dense: fewer steps)" if dense_10k else "")
            for impl, rate, spikes, same in impl_rows:
                rows.append((label, "yes" if hebbian else "no", impl, rate, spikes, same, note))
            print(f"done: {label} hebbian={hebbian}", file=sys.stderr)
    session_cpu_s = platform_session_cpu_s()
    rows.append(("platform", "yes", "CognitivePlatform 180 s @ 50 Hz",
                 f"{session_cpu_s:.3f} s CPU", "", "", "9,000 steps"))  # fmt: skip
    head = ("network", "Hebbian", "implementation", "steps/s (CPU)", "spikes",
            "= numpy reference", "run")  # fmt: skip
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    print("Spike response network (eqs. 15-19); rates per second of CPU time on a shared machine")
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


def platform_session_cpu_s() -> float:
    """CPU seconds of a 180-s session of the cognitive platform at 50 Hz (random walk inputs)."""
    from pacavatar.learn.platform import CognitivePlatform

    rng = np.random.default_rng(0)
    T = 9000
    pts = rng.uniform([0, 0], [6, 4], size=(T // 5 + 1, 20, 2))
    leans = np.clip(np.cumsum(rng.normal(0, 0.05, (T, 2)), axis=0), -1, 1)
    places = np.clip(2.0 + np.cumsum(rng.normal(0, 0.02, (T, 2)), axis=0), 0, 6)
    warm = CognitivePlatform(seed=1)
    for k in range(200):
        warm.observe_free_space(pts[k])
        warm.observe_action(leans[k])
        warm.step(k * 0.02, places[k], leans[k])
    cog = CognitivePlatform(seed=0)
    t0 = time.process_time()
    for k in range(T):
        if k % 5 == 0:
            cog.observe_free_space(pts[k // 5])
        cog.observe_action(leans[k])
        cog.step(k * 0.02, places[k], leans[k])
    return time.process_time() - t0


if __name__ == "__main__":
    main()
