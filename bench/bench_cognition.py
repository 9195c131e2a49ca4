"""The cognitive platform's share of a session's CPU time (issue 9's goal: <= 5 %).

    python bench/bench_cognition.py [--duration 60] [--seed 0] [--devices emulated] [--baseline DIR]

Each row is one whole lockstep session (``Session(cfg).run()``, with its MCAP recording as
``pacavatar demo`` makes it unless ``--no-record``; the report after the session is not counted) in a
fresh subprocess with the numba cache warm. Inside it, every call into the cognition node
(``CognitionNode.step`` and ``CognitionNode.on_message``: the GNGs, the SNN, the Hebbian
association, the read-outs, the prediction scoring, the map sampling) is timed with the thread's
CPU clock (the node runs on the session's thread), and the whole ``run()`` with the process's CPU
clock: the session's own threads are in it (the camera renders part of each frame's rows on a
helper thread, ``world/camera.py``), which the session thread's clock alone (``main thread s``)
leaves out; ``share`` is the node's CPU over the session's. ``scoring`` is the part of ``step`` spent in the prediction
scorer (``learn/scoring.py``, the k-NN peer), which measures the platform rather than being part of it.
``timer s`` is the bench's own cost inside that measure: a thread CPU clock read is a system call (about
3 us on the development VM, where a cognition step costs some 60 us and a gaze sample's ``on_message``
well under one), so each timed call adds about one read's cost and the scorer's nested timing two; it is
calibrated in the child before the session and ``cognition - timer`` leaves it out.

``--baseline DIR`` runs the same session on the sources of another checkout (``DIR/src``, e.g.
``git worktree add /tmp/base 1b5bb4c``) in the same invocation, interleaved ``--repeat`` times,
so a shared machine's load affects both alike. Compare CPU seconds, not wall time.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import textwrap

from _child import run_child  # bench/_child.py: the shared child-process runner

CHILD = textwrap.dedent(
    """
    import json, sys, time
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.learn import scoring
    from pacavatar.nodes import cognition as cogmod
    from pacavatar.nodes.session import Session

    acc = {"step": 0.0, "msg": 0.0, "score": 0.0, "steps": 0, "n_step": 0, "n_msg": 0, "n_score": 0}
    clock = time.thread_time

    def timed(fn, key):
        n_key = "n_" + key
        def wrapper(*a, **k):
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += clock() - t0
                acc[n_key] += 1
        return wrapper

    # the timer's own cost inside what it measures (a thread CPU clock read is a system call, ~1-3 us on
    # a VM): an empty function timed, and one timing another, as the session's calls are (step times
    # the scorer's record inside it); the least of several rounds, before the session
    def nop():
        return None

    def calibrate(fn, key, n=4000, rounds=7):
        best = float("inf")
        for _ in range(rounds):
            acc[key] = 0.0
            for _ in range(n):
                fn()
            best = min(best, acc[key] / n)
        return best

    acc["cal"] = acc["n_cal"] = acc["cal_in"] = acc["n_cal_in"] = 0
    outer = timed(nop, "cal")
    c_outer = calibrate(outer, "cal")
    inner = timed(nop, "cal_in")
    c_nested = calibrate(timed(inner, "cal"), "cal") - c_outer  # what a timed call inside a timed one adds

    N = cogmod.CognitionNode
    N.step = timed(N.step, "step")
    N.on_message = timed(N.on_message, "msg")
    scoring.PredictionScorer.record = timed(scoring.PredictionScorer.record, "score")
    dur, seed, devices, mcap = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] or None
    cfg = SystemConfig(session=SessionConfig(duration_s=dur, seed=seed, devices=devices))
    s = Session(cfg, mcap_path=mcap)
    t0, p0 = clock(), time.process_time()
    r = s.run()
    run_cpu, proc_cpu = clock() - t0, time.process_time() - p0
    summ = s.cognition.summary()
    timer_s = (acc["n_step"] + acc["n_msg"]) * c_outer + acc["n_score"] * c_nested
    print(json.dumps({"run_cpu_s": proc_cpu, "thread_cpu_s": run_cpu, "cog_cpu_s": acc["step"] + acc["msg"],
                      "timer_cpu_s": timer_s, "timer_us": [1e6 * c_outer, 1e6 * c_nested],
                      "step_cpu_s": acc["step"],
                      "msg_cpu_s": acc["msg"], "score_cpu_s": acc["score"],
                      "rms_cm": r.metrics.score.rms_m * 100,
                      "perceptual_nodes": summ["perceptual_nodes"], "action_nodes": summ["action_nodes"],
                      "prediction_rmse": summ.get("prediction_rmse", float("nan"))}))
    """
)


def run_row(src: str, duration: float, seed: int, devices: str, record: bool) -> dict | str:
    with tempfile.TemporaryDirectory() as d:
        mcap = os.path.join(d, "s.mcap") if record else ""
        return run_child(CHILD, [str(duration), str(seed), devices, mcap], src=src)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--devices", choices=("emulated", "sim"), default="emulated")
    ap.add_argument("--no-record", action="store_true", help="no MCAP recording (the demo records one)")
    ap.add_argument("--repeat", type=int, default=1, help="rows per tree, interleaved")
    ap.add_argument("--baseline", default=None, help="another checkout whose src/ runs the same session")
    args = ap.parse_args()
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    trees = ([("baseline", os.path.join(args.baseline, "src"))] if args.baseline else []) + [("this tree", here)]
    rec = "no recording" if args.no_record else "MCAP recording"
    print(
        f"session of {args.duration:.0f} s simulated, seed {args.seed}, devices {args.devices}, {rec}, "
        "one process per row\n"
    )
    print(
        f"{'tree':10s} {'session cpu s':>13s} {'main thread s':>13s} {'cognition cpu s':>15s} {'share':>7s} "
        f"{'(scoring)':>9s} {'(on_message)':>12s} {'RMS cm':>7s} {'nodes p/a':>9s} {'pred rmse':>9s} "
        f"{'timer s':>7s} {'cognition - timer':>17s} {'share':>7s}"
    )
    timers = []
    for _ in range(max(1, args.repeat)):
        for tag, src in trees:
            r = run_row(src, args.duration, args.seed, args.devices, not args.no_record)
            if isinstance(r, str):
                print(f"{tag:10s} FAILED\n{r}")
                return 1
            timers.append((tag, r["timer_us"]))
            print(
                f"{tag:10s} {r['run_cpu_s']:13.2f} {r['thread_cpu_s']:13.2f} {r['cog_cpu_s']:15.3f} "
                f"{100 * r['cog_cpu_s'] / r['run_cpu_s']:6.2f}% "
                f"{100 * r['score_cpu_s'] / r['run_cpu_s']:8.2f}% {100 * r['msg_cpu_s'] / r['run_cpu_s']:11.2f}% "
                f"{r['rms_cm']:7.2f} {r['perceptual_nodes']:4.0f}/{r['action_nodes']:<4.0f} "
                f"{r['prediction_rmse']:9.4f} "
                f"{r['timer_cpu_s']:7.3f} {r['cog_cpu_s'] - r['timer_cpu_s']:17.3f} "
                f"{100 * (r['cog_cpu_s'] - r['timer_cpu_s']) / r['run_cpu_s']:6.2f}%"
            )
    print(
        "\nshare = CPU in the cognition node (its thread's clock) / CPU of the whole session loop (the process's"
        " clock: every thread of the session)."
    )
    print("timer per call (us): " + ", ".join(f"{tag} {u[0]:.2f} / nested {u[1]:.2f}" for tag, u in timers))
    print(
        "timer s = the bench's own clock reads inside the cognition's measure: calls timed x the cost of timing an"
        " empty call (and the scorer's record, timed inside step, x what a nested timed call adds), calibrated in"
        " the same process before the session; 'cognition - timer' and its share leave them out (a session"
        " without the bench does not pay them)."
    )
    print("Goal: <= 5 %.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
