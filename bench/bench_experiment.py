"""Sessions per minute of ``pacavatar experiment`` on the process backend and on Ray, with 1 and
2 workers, and the scaling from 1 to 2 (goal: >= 1.8x, issue 13).

    python bench/bench_experiment.py [--seeds 6] [--sessions 3] [--duration 60] [--modes full] [--repeat 1]
    python bench/bench_experiment.py --quick          # 4 chains of 2 sessions of 20 s a row, each row twice
    python bench/bench_experiment.py --session-threads 2,1   # each row with 2 threads per session, then 1

The default sessions are those of the experiment that docs/experiment.md reports (60 s: the 16 s
calibration, then 44 s of driving); --quick's 20 s sessions are 80 % calibration and ~1.2 s of work
each, short enough that fixed costs (a chain's first session, the gap before the next chain, the
last chain running alone) weigh more than in any real run.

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
With ``--repeat N`` the backends and the 1- and 2-worker runs take turns N times and each row keeps its
fastest run, so a burst of load on a shared machine does not land on one backend or worker count only.
"cpu s/session" is the mean of the sessions' own CPU seconds: when it grows from 1 to 2 workers, the
two workers did not each have a core (the scaling then measures the machine, not the backend). The
load average is printed before each row; the last column checks that every row produced the same
results.csv apart from the timing columns, and "nice" is the workers' niceness (run.json's
``worker_niceness``: both backends' workers run at the command's). "thr" is the threads each session
ran on (``--session-threads``, run.json's ``session_threads``): 2 = the camera's frames on a second
thread, 1 = one core a session, the same results; ``--session-threads 2,1`` runs every row with
each, taking turns.

A second table says where the chains' time went, from each process of the run's tree sampled every
0.2 s (``/proc``): the CPU seconds of the workers, the driver and each of Ray's daemons between the
first chain submitted and the last one back, and the workers' run-queue wait (runnable, no core
free): numbers a busy machine changes far less than wall times.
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
import threading
import time
from collections import defaultdict
from pathlib import Path

from pacavatar.experiment.chain import TIMING_COLUMNS as TIMING  # the columns that differ run to run


def _results_without_timing(path: Path) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            w.writerow(["" if k in TIMING else v for k, v in r.items()])
    return buf.getvalue()


_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
# a Ray process's role by its name (comm, or the script it runs); a process-backend worker is "worker"
_RAY_DAEMONS = {"raylet": "raylet", "gcs_server": "gcs", "ray::DashboardA": "agents", "ray::RuntimeEnv": "agents"}


def _proc(pid: int) -> tuple[str, int, float, float] | None:
    """(name, parent pid, CPU s, run-queue wait s summed over its threads) of a live process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            st = f.read()
        fields = st[st.rindex(")") + 2 :].split()
        name = st[st.index("(") + 1 : st.rindex(")")]
        wait_ns = 0
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                wait_ns += int(f.read().split()[1])  # time runnable but not running (a core was busy)
        return name, int(fields[1]), (int(fields[11]) + int(fields[12])) / _TICK, wait_ns / 1e9
    except (OSError, ValueError, IndexError):
        return None


def _name_and_parent(pid: int) -> tuple[str, int] | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            st = f.read()
        return st[st.index("(") + 1 : st.rindex(")")], int(st[st.rindex(")") + 2 :].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def _role(pid: int, name: str, root: int) -> str:
    if pid == root:
        return "driver"
    if name in _RAY_DAEMONS:
        return _RAY_DAEMONS[name]
    if name.startswith("ray::"):
        return "worker"
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "other"
    if b"default_worker" in cmd:  # a Ray worker not yet named after its task
        return "worker"
    if b"log_monitor" in cmd:
        return "log monitor"
    if b"/ray/" in cmd:  # the autoscaler's monitor.py, the dashboard's head process
        return "ray other"
    return "worker" if name.startswith("python") else "other"


class _Sampler(threading.Thread):
    """Every 0.2 s, each process of a run's tree: CPU and run-queue wait, so that the bench can say
    what each role (the driver, the workers, Ray's daemons) took over the chains alone (run.json's
    ``chains_monotonic_s``). Finds new processes of the tree every 2 s and reads only those between
    (about 1 % of a core for a Ray run's dozen processes, less for the process backend's three)."""

    def __init__(self, root: int) -> None:
        super().__init__(daemon=True)
        self.root = root
        self.samples: list[tuple[float, dict[int, tuple[str, float, float]]]] = []
        self.roles: dict[int, str] = {}
        self.stop = threading.Event()

    def _rescan(self) -> None:
        parents: dict[int, tuple[str, int]] = {}
        for d in os.listdir("/proc"):
            if d.isdigit() and (p := _name_and_parent(int(d))) is not None:
                parents[int(d)] = p
        tree, frontier = {self.root}, {self.root}
        while frontier:
            frontier = {pid for pid, (_, pp) in parents.items() if pp in frontier and pid not in tree}
            tree |= frontier
        for pid in tree - set(self.roles):
            if pid in parents:
                self.roles[pid] = _role(pid, parents[pid][0], self.root)

    def run(self) -> None:
        last_scan = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now - last_scan >= 2.0:
                self._rescan()
                last_scan = now
            snap = {}
            for pid, role in self.roles.items():
                if (p := _proc(pid)) is not None:
                    snap[pid] = (role, p[2], p[3])
            self.samples.append((time.monotonic(), snap))
            self.stop.wait(0.2)

    def over(self, t0: float, t1: float) -> dict[str, list[float]]:
        """Per role: [CPU s, run-queue wait s, processes] between the last sample before ``t0`` and
        the first after ``t1`` (a process gone before then counts up to its last sample)."""
        before = [s for t, s in self.samples if t <= t0] or [self.samples[0][1]]
        start = before[-1]
        last: dict[int, tuple[str, float, float]] = {}
        for t, s in self.samples:
            last.update(s)
            if t >= t1:
                break
        out: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
        for pid, (role, cpu, wait) in last.items():
            _, cpu0, wait0 = start.get(pid, (role, 0.0, 0.0))
            acc = out[role]
            acc[0] += cpu - cpu0
            acc[1] += wait - wait0
            acc[2] += 1 if cpu - cpu0 > 0.05 else 0
        return dict(out)


def _run_once(
    args: argparse.Namespace, backend: str, workers: int, out: Path, env: dict, threads: str = "auto"
) -> dict | str:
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
        "--session-threads",
        threads,
        "--no-progress",
    ]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as p:
        sampler = _Sampler(p.pid)
        sampler.start()
        _, err = p.communicate()
    wall = time.perf_counter() - t0
    sampler.stop.set()
    sampler.join()
    if p.returncode != 0:
        return f"exit {p.returncode}: {err.strip()[-500:]}"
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
        "nice": ",".join(str(n) for n in meta.get("worker_niceness", [])),
        "threads": meta.get("session_threads", 2),
        "roles": sampler.over(*meta["chains_monotonic_s"]),
    }


_ROLES = ("driver", "raylet", "gcs", "agents", "log monitor", "ray other", "other")


def _print_accounting(rows: list[tuple[str, str, int, dict]]) -> None:
    """CPU seconds of each kind of process over the chains, and the workers' run-queue wait: what
    the chains' time went to, in numbers that a busy machine changes far less than wall times."""
    print("\nover the chains (first chain submitted to last one back), CPU s by process, and the workers' wait s")
    hdr = f"{'backend':8s} {'thr':>4s} {'workers':>7s} {'chains s':>8s} {'worker cpu':>10s} {'worker wait':>11s} "
    hdr += " ".join(f"{r:>{max(6, len(r))}s}" for r in _ROLES)
    print(hdr)
    print("-" * len(hdr))
    for backend, threads, workers, r in rows:
        roles = r["roles"]
        w = roles.get("worker", [0.0, 0.0, 0.0])
        cells = " ".join(f"{roles.get(x, [0.0])[0]:{max(6, len(x))}.2f}" for x in _ROLES)
        print(f"{backend:8s} {threads:>4s} {workers:7d} {r['run_s']:8.1f} {w[0]:10.2f} {w[1]:11.2f} {cells}")
    print(
        "worker cpu: the workers' CPU (with thr 2 a session makes its camera frames on a second thread: it can exceed "
        "workers x chains s);"
    )
    print("worker wait: their threads' time runnable with no free core (/proc/PID/task/*/schedstat);")
    print("agents: Ray's dashboard and runtime-env agents; ray other: its autoscaler monitor and dashboard head;")
    print("other: the rest of the run's process tree (git, the process pool's manager).")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=None, help="chains (one seed each) per row (default 6; quick 4)")
    ap.add_argument("--sessions", type=int, default=None, help="consecutive sessions per chain (default 3; quick 2)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per session (default 60; quick 20)")
    ap.add_argument("--modes", default="full")
    ap.add_argument("--profile", default="healthy")
    ap.add_argument("--backends", default="process,ray", help="comma-separated, of process, ray")
    ap.add_argument("--repeat", type=int, default=None, help="runs per row, alternating 1 and 2 workers; the fastest")
    ap.add_argument("--quick", action="store_true", help="4 chains of 2 sessions of 20 s a row, each row twice")
    ap.add_argument(
        "--session-threads", default="auto", help="comma-separated, of auto, 1, 2: the experiment's --session-threads"
    )
    args = ap.parse_args(argv)
    thread_list = [t.strip() for t in args.session_threads.split(",") if t.strip()]
    args.seeds = args.seeds if args.seeds is not None else (4 if args.quick else 6)
    args.sessions = args.sessions if args.sessions is not None else (2 if args.quick else 3)
    args.duration = args.duration if args.duration is not None else (20.0 if args.quick else 60.0)
    args.repeat = args.repeat if args.repeat is not None else (2 if args.quick else 1)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    counts_ok = min(args.seeds, args.sessions, args.repeat) >= 1 and args.duration > 0
    bad_threads = not thread_list or any(t not in ("auto", "1", "2") for t in thread_list)
    if not counts_ok or bad_threads or any(b not in ("process", "ray") for b in backends):
        print(
            "bench_experiment: --seeds, --sessions, --repeat >= 1, --duration > 0, --backends of process, ray, "
            "--session-threads of auto, 1, 2",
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
        f"{'backend':8s} {'thr':>4s} {'workers':>7s} {'load':>5s} {'sessions':>8s} {'whole s':>7s} {'start s':>7s} "
        f"{'chains s':>8s} {'sess/min':>8s} {'cpu s/session':>13s} {'scaling':>7s} {'whole x':>7s} "
        f"{'same results':>12s} {'nice':>4s}"
    )
    print(hdr)
    print("-" * len(hdr))
    ref_csv = None
    rows_done: list[tuple[str, str, int, dict]] = []
    with tempfile.TemporaryDirectory() as d:
        # the backends take turns, run by run, and so do the worker counts: a burst of load on a shared
        # machine lands on both backends and both counts rather than on one row
        best: dict[tuple[str, str, int], dict] = {}
        for k in range(args.repeat):
            for threads in thread_list if k % 2 == 0 else thread_list[::-1]:
                for backend in backends if k % 2 == 0 else backends[::-1]:
                    for workers in (1, 2) if k % 2 == 0 else (2, 1):
                        out = Path(d) / f"{backend}{workers}-t{threads}-{k}"
                        r = _run_once(args, backend, workers, out, env, threads)
                        if isinstance(r, str):
                            print(f"{backend:8s} {threads:>4s} {workers:7d} FAILED ({r})")
                            return 1
                        key = (threads, backend, workers)
                        if key not in best or r["run_s"] < best[key]["run_s"]:
                            best[key] = r
        for threads in thread_list:
            for backend in backends:
                for workers in (1, 2):
                    r = best[threads, backend, workers]
                    r["rate"] = 60.0 * r["n"] / r["run_s"]
                    ref_csv = ref_csv if ref_csv is not None else r["csv"]
                    scaling = whole = ""
                    if workers == 2:
                        one = best[threads, backend, 1]
                        scaling = f"{r['rate'] / one['rate']:.2f}x"
                        whole = f"{(one['wall'] / one['n']) / (r['wall'] / r['n']):.2f}x"
                    print(
                        f"{backend:8s} {str(r['threads']):>4s} {workers:7d} {r['load']:5.1f} {r['n']:8d} "
                        f"{r['wall']:7.1f} {r['start_s']:7.1f} "
                        f"{r['run_s']:8.1f} {r['rate']:8.1f} {r['cpu_per_session']:13.2f} {scaling:>7s} {whole:>7s} "
                        f"{'yes' if r['csv'] == ref_csv else 'NO':>12s} {r['nice']:>4s}"
                    )
                    rows_done.append((backend, str(r["threads"]), workers, r))
    _print_accounting(rows_done)
    print(f"\nload average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print("sess/min = sessions over the chains' time; scaling = that with 2 workers over 1 worker (goal >= 1.8x);")
    print("whole x = the same over the whole subprocess (start-up, imports, summary, shut-down included);")
    print("load = the 1-minute load average when the row's (fastest) run started: above ~0.5 the second core was busy.")
    print("nice = the workers' niceness (run.json worker_niceness; Ray's own default, 15, is below every process)")
    print("thr = threads per session (run.json session_threads; 1 = one core a session, the same results)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
