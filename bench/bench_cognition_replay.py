"""The cognition node's CPU on a replay of one session's inputs, and a digest of everything it put out.

    python bench/bench_cognition_replay.py capture OUT.pkl [--duration 60] [--seed 0] [--model DIR]
    python bench/bench_cognition_replay.py replay OUT.pkl [--repeat 8]

``capture`` runs one lockstep session (``devices="emulated"``, no recording; ``--model DIR``: a
returning session from that model folder, which it saves at the end) and pickles, in order, every
call the session made into its cognition node (``step`` and ``on_message``, arguments as they
were then) with the node's constructor arguments and the loaded platform's state.

``replay`` feeds the calls to fresh nodes in this process: first once untimed for the digest,
then ``--repeat`` times timed with the process's CPU clock (``first_s`` is the first of these, in
a process whose numba kernels are still to be loaded from the cache; ``cpu_s`` the others). The
digest covers every step's state (time, neuron ids, spikes, driven nodes, the whole prediction),
every message the node published (``cognition/graph``, events), the snapshots, the trace, the
summary with the prediction scores, and the platform's ``state_dict`` (what the model folder
holds): a CPU change that keeps the digest changed none of the node's outputs. Run the replay with
each tree's sources first on the path (``PYTHONPATH=TREE/src``) to compare two trees on the same
inputs; under load, compare the minima of many repeats.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import inspect
import json
import pickle
import time
from typing import Any

import numpy as np


def capture(out: str, duration: float, seed: int, model: str | None) -> int:
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes import cognition as cogmod
    from pacavatar.nodes.session import Session

    N = cogmod.CognitionNode
    rec: dict[str, Any] = {"calls": [], "init": None}
    node: list[Any] = []
    orig_init, orig_step, orig_msg = N.__init__, N.step, N.on_message

    def init(self: Any, *a: Any, **kw: Any) -> None:
        orig_init(self, *a, **kw)
        if rec["init"] is None:  # the session's node (the first one built)
            k = inspect.signature(orig_init).bind(self, *a, **kw).arguments
            pf = k.get("platform")
            st = None if pf is None else copy.deepcopy(pf.state_dict())
            keep = ("config", "seed", "map_source", "samples_per_map", "snapshot_times_s", "attention_hold_s",
                    "prior_from_samples")  # fmt: skip
            rec["init"] = {
                **{name: k[name] for name in keep if name in k},
                "platform_state": st,
                "platform_config": None if pf is None else pf.config,
            }
            node.append(self)

    def step(self: Any, *a: Any) -> Any:
        if node and node[0] is self:
            rec["calls"].append(pickle.dumps(("s", a), protocol=5))
        return orig_step(self, *a)

    def on_message(self: Any, *a: Any) -> None:
        if node and node[0] is self:
            rec["calls"].append(pickle.dumps(("m", a), protocol=5))
        orig_msg(self, *a)

    N.__init__, N.step, N.on_message = init, step, on_message  # type: ignore[method-assign]
    cfg = SystemConfig(session=SessionConfig(duration_s=duration, seed=seed, devices="emulated"))
    Session(cfg, model_dir=model).run()
    with open(out, "wb") as f:
        pickle.dump(rec, f, protocol=5)
    print(f"{len(rec['calls'])} calls into the cognition node written to {out}")
    return 0


def _array(h: Any, a: Any) -> None:
    a = np.asarray(a)
    h.update(f"{a.dtype}{a.shape}".encode())
    h.update(np.ascontiguousarray(a).tobytes())


def _run(rec: dict[str, Any], calls: list[tuple[str, tuple[Any, ...]]], digest: bool) -> tuple[float, str, Any]:
    from pacavatar.learn.platform import CognitivePlatform
    from pacavatar.nodes.cognition import CognitionNode

    h = hashlib.sha256()

    def publish(topic: str, msg: Any) -> None:
        if digest:
            h.update(topic.encode())
            h.update(pickle.dumps(msg, protocol=5))

    ini = dict(rec["init"])
    st, pc = ini.pop("platform_state"), ini.pop("platform_config")
    platform = None
    if st is not None:
        platform = CognitivePlatform.from_state(st[0], {k: np.array(v, copy=True) for k, v in st[1].items()}, pc)
    node = CognitionNode(**ini, platform=platform, publish=publish)
    t0 = time.process_time()
    for kind, a in calls:
        if kind == "s":
            state = node.step(*a)
            if digest:
                h.update(repr(state.t_s).encode())
                for x in state[1:5]:
                    _array(h, x)
                h.update(repr(dataclasses.astuple(state.prediction)).encode())
        else:
            node.on_message(*a)
    cpu = time.process_time() - t0
    if digest:
        h.update(repr(sorted(node.summary().items())).encode())
        h.update(repr(node.trace).encode())
        for t, snap, _place, _map in node.snapshots:
            h.update(repr(t).encode())
            for k in sorted(snap):
                h.update(k.encode())
                _array(h, snap[k])
        meta, arrays = node.platform.state_dict()
        h.update(json.dumps(meta, sort_keys=True, default=repr).encode())
        for k in sorted(arrays):
            h.update(k.encode())
            _array(h, arrays[k])
        h.update(repr(node.n_attentional_points).encode())
    return cpu, h.hexdigest()[:16], node


def replay(path: str, repeat: int) -> int:
    with open(path, "rb") as f:
        rec = pickle.load(f)  # (a file capture wrote)
    calls = [pickle.loads(c) for c in rec["calls"]]
    cpus = [_run(rec, calls, False)[0] for _ in range(max(1, repeat + 1))]
    _, digest, node = _run(rec, calls, True)
    first, rest = cpus[0], sorted(cpus[1:]) or [cpus[0]]  # (--repeat 0: the first run is all there is)
    steps = sum(k == "s" for k, _ in calls)
    print(json.dumps({"digest": digest, "steps": steps, "calls": len(calls), "first_s": round(first, 4),
                      "min_s": round(rest[0], 4), "median_s": round(rest[len(rest) // 2], 4),
                      "scores": node.prediction_scores()}))  # fmt: skip
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("out")
    c.add_argument("--duration", type=float, default=60.0)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--model", default=None, help="a returning session: the operator's model folder")
    r = sub.add_parser("replay")
    r.add_argument("path")
    r.add_argument("--repeat", type=int, default=8)
    args = ap.parse_args()
    if args.cmd == "capture":
        return capture(args.out, args.duration, args.seed, args.model)
    return replay(args.path, args.repeat)


if __name__ == "__main__":
    raise SystemExit(main())
