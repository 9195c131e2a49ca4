"""Sessions per minute of ``pacavatar experiment`` on the process backend and on Ray, with 1 and
2 workers, and the scaling from 1 to 2 (goal: >= 1.8x, issue 13).

    python bench/bench_experiment.py [--seeds 6] [--sessions 3] [--duration 45] [--modes full] [--repeat 1]
    python bench/bench_experiment.py --quick          # 4 chains of 2 sessions of 20 s a row, each row twice

Each row is one whole ``pacavatar experiment`` in a fresh subprocess: ``--seeds`` chains (profile
healthy, an even number so that two workers can share them equally) of ``--sessions`` consecutive
sessions each, the second and later from the previous one's model, as the experiment runs them; so
every worker count runs the same sessions. Three times are read per run: "whole" is the
subprocess's wall time (Python start, imports, Ray's start-up, the workers, the summary and
plots, Ray's shut-down: what a user waits for); "start" is ``run.json``'s ``startup_s`` (the
backend ready: Ray started, and on both backends every worker holding the session code and the
numba kernels, ``backends.preload``: the process backend loads them in the parent and forks, Ray
runs one warm-up task per worker); "chains" is ``run.json``'s ``chains_s``, from the first chain
submitted to the last one back (without start-up and shut-down: the part that scales with workers,
timed the same way on both backends). The scaling (the goal) is the chains' sessions per minute
with 2 workers over 1; "whole x" is the same ratio of whole times, where the fixed start-up does
not scale. The session count is read from results.csv (a mode such as ``filter`` adds chains).
With ``--repeat N`` the 1- and 2-worker runs of a backend alternate N times and each row keeps its
fastest run, so a burst of load on a shared machine does not land on one worker count only.
"cpu s/session" is the mean of the sessions' own CPU seconds: when it grows from 1 to 2 workers, the
two workers did not each have a core (the scaling then measures the machine, not the backend). The
load average is printed before each row; the last column checks that every row produced the same
results.csv apart from the timing columns.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pacavatar.experiment.chain import TIMING_COLUMNS as TIMING  # the columns that differ run to run


def _results_without_timing(path: Path) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            w.writerow(["" if k in TIMING else v for k, v in r.items()])
    return buf.getvalue()


def _run_once(args: argparse.Namespace, backend: str, workers: int, out: Path, env: dict) -> dict | str:
    cmd = [
        sys.executable,
        "-m",
        "pacavatar.experiment",
        "--profiles",
        args.profile,
        "--seeds",
        str(args.seeds),
        "--sessions",
        str(args.sessions),
        "--modes",
        args.modes,
        "--duration",
        str(args.duration),
        "--jobs",
        str(workers),
        "--backend",
        backend,
        "--out",
        str(out),
        "--no-progress",
    ]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return f"exit {p.returncode}: {p.stderr.strip()[-500:]}"
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    cpu = [float(r["cpu_s"]) for r in rows if r.get("cpu_s")]
    meta = json.loads((out / "run.json").read_text())
    return {
        "wall": wall,
        "start_s": meta["startup_s"],
        "run_s": meta["chains_s"],
        "n": len(rows),
        "cpu_per_session": sum(cpu) / len(cpu) if cpu else float("nan"),
        "load": load,
        "csv": _results_without_timing(out / "results.csv"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=None, help="chains (one session each) per row (default 6; quick 4)")
    ap.add_argument("--sessions", type=int, default=None, help="consecutive sessions per chain (default 3; quick 2)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per session (default 45; quick 20)")
    ap.add_argument("--modes", default="full")
    ap.add_argument("--profile", default="healthy")
    ap.add_argument("--backends", default="process,ray", help="comma-separated, of process, ray")
    ap.add_argument("--repeat", type=int, default=None, help="runs per row, alternating 1 and 2 workers; the fastest")
    ap.add_argument("--quick", action="store_true", help="4 chains of 2 sessions of 20 s a row, each row twice")
    args = ap.parse_args(argv)
    args.seeds = args.seeds if args.seeds is not None else (4 if args.quick else 6)
    args.sessions = args.sessions if args.sessions is not None else (2 if args.quick else 3)
    args.duration = args.duration if args.duration is not None else (20.0 if args.quick else 45.0)
    args.repeat = args.repeat if args.repeat is not None else (2 if args.quick else 1)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    counts_ok = min(args.seeds, args.sessions, args.repeat) >= 1 and args.duration > 0
    if not counts_ok or any(b not in ("process", "ray") for b in backends):
        print(
            "bench_experiment: --seeds, --sessions, --repeat >= 1, --duration > 0, --backends of process, ray",
            file=sys.stderr,
        )
        return 2
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    print(
        f"{args.seeds} chains of {args.sessions} sessions of {args.duration:.0f} s a row ({args.profile}, modes "
        f"{args.modes}), one process a run, fastest of {args.repeat} run(s) a row"
    )
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores\n")
    hdr = (
        f"{'backend':8s} {'workers':>7s} {'load':>5s} {'sessions':>8s} {'whole s':>7s} {'start s':>7s} "
        f"{'chains s':>8s} {'sess/min':>8s} {'cpu s/session':>13s} {'scaling':>7s} {'whole x':>7s} "
        f"{'same results':>12s}"
    )
    print(hdr)
    print("-" * len(hdr))
    ref_csv = None
    with tempfile.TemporaryDirectory() as d:
        for backend in backends:
            best: dict[int, dict] = {}
            for k in range(args.repeat):
                for workers in (1, 2) if k % 2 == 0 else (2, 1):
                    r = _run_once(args, backend, workers, Path(d) / f"{backend}{workers}-{k}", env)
                    if isinstance(r, str):
                        print(f"{backend:8s} {workers:7d} FAILED ({r})")
                        return 1
                    if workers not in best or r["run_s"] < best[workers]["run_s"]:
                        best[workers] = r
            for workers in (1, 2):
                r = best[workers]
                r["rate"] = 60.0 * r["n"] / r["run_s"]
                ref_csv = ref_csv if ref_csv is not None else r["csv"]
                scaling = whole = ""
                if workers == 2:
                    scaling = f"{r['rate'] / best[1]['rate']:.2f}x"
                    whole = f"{(best[1]['wall'] / best[1]['n']) / (r['wall'] / r['n']):.2f}x"
                print(
                    f"{backend:8s} {workers:7d} {r['load']:5.1f} {r['n']:8d} {r['wall']:7.1f} {r['start_s']:7.1f} "
                    f"{r['run_s']:8.1f} {r['rate']:8.1f} {r['cpu_per_session']:13.2f} {scaling:>7s} {whole:>7s} "
                    f"{'yes' if r['csv'] == ref_csv else 'NO':>12s}"
                )
    print(f"\nload average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print("sess/min = sessions over the chains' time; scaling = that with 2 workers over 1 worker (goal >= 1.8x);")
    print("whole x = the same over the whole subprocess (start-up, imports, summary, shut-down included);")
    print("load = the 1-minute load average when the row's (fastest) run started: above ~0.5 the second core was busy.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
