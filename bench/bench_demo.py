"""Real-time factor and peak memory of the simulated session (the `pacavatar demo` job).

    python bench/bench_demo.py [--duration 180] [--seed 0]

Each row is one whole session in a fresh subprocess (so JIT-cache loading and imports count, as
they do for a user, and peak RSS is that process's own), recording included unless the row says
otherwise. Rows: the default demo (real drivers over byte-exact emulators, MCAP recording), the
direct simulated devices, and the default without a recording — the latter two show what the byte
protocols and the recording cost — and the first run of a fresh clone (the default demo with an
empty numba cache, ``NUMBA_CACHE_DIR`` pointed at a new folder, so every kernel compiles; the
background compilation of ``pacavatar/jit.py`` runs as it would for a user).

``--baseline DIR`` runs the same rows on the sources of another checkout (``DIR/src``, e.g.
``git worktree add /tmp/base e5ff54a``) in the same invocation, so a shared machine's load
affects both alike; ``cpu s`` is the process's own CPU time (``time.process_time``, children
excluded), the fairer comparison when other jobs share the cores; ``+child s`` is the CPU time of
its child processes (the report's figure worker, the cold cache's compile helper) and ``child MB``
the largest child's peak RSS (a forked child shares most of its pages with the parent).
Goals: >= 20x real time for the default session, <= 30 s for the first run, peak < 400 MB.

A second table splits each row's loop on its critical path: the session thread's CPU, its waits for
the camera's frames (made on the camera's thread, one frame period each at most), the rest (waiting
for the GIL, the OS), and the wall time the camera's thread spent making frames (``PipelinedCamera``,
timed from outside in the child; a tree without it leaves the row out).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import textwrap

from _child import run_child  # bench/_child.py: the shared child-process runner

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:  # as `pacavatar demo` does first: a cold cache's compile helpers start before the imports
        from pacavatar.jit import start_early
        start_early()
    except ImportError:  # (an older checkout, --baseline)
        pass
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes.session import Session
    from pacavatar.record.report import write_report
    dur, seed, devices, record, out = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1", sys.argv[5]
    cfg = SystemConfig(session=SessionConfig(duration_s=dur, seed=seed, devices=devices))
    cam = {"wait_s": 0.0, "busy_s": 0.0}  # the loop's waits for camera frames; the frames' making, any thread
    try:  # the two halves of the loop's critical path: its own thread, and the camera frames it waits for
        from pacavatar.devices.camera.pipelined import PipelinedCamera as _PC
        _read, _make = _PC.read, _PC._make
        def _timed_read(self):
            w, c = time.perf_counter(), time.thread_time()
            try:
                return _read(self)
            finally:
                cam["wait_s"] += (time.perf_counter() - w) - (time.thread_time() - c)
        def _timed_make(self, job):
            w = time.perf_counter()
            try:
                return _make(self, job)
            finally:
                cam["busy_s"] += time.perf_counter() - w
        _PC.read, _PC._make = _timed_read, _timed_make
    except (ImportError, AttributeError):  # (an older checkout, --baseline)
        pass
    t1 = time.perf_counter()
    s = Session(cfg, mcap_path=(out + "/s.mcap") if record else None)
    l0, m0 = time.perf_counter(), time.thread_time()
    r = s.run()
    t2 = time.perf_counter()
    loop_cpu_s, loop_s = time.thread_time() - m0, t2 - l0
    if record:
        write_report(out + "/r.html", r)
    t3 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    jit = None
    try:  # a background compile helper (cold cache) must not run on into the next row
        from pacavatar import jit as _jit
        jit = _jit.queue_stats() if hasattr(_jit, "queue_stats") else None
        _jit.stop_helper()
    except ImportError:
        pass
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(json.dumps({"import_s": t1 - t0, "run_s": t2 - t1, "report_s": t3 - t2, "total_s": t3 - t0, "rss_mb": rss,
                      "cpu_s": time.process_time() - c0, "child_cpu_s": ch.ru_utime + ch.ru_stime,
                      "child_mb": ch.ru_maxrss / 1024.0,
                      "rms_cm": r.metrics.score.rms_m * 100, "within10": r.metrics.score.within_10cm_pct,
                      "jit": jit, "loop_s": loop_s, "loop_cpu_s": loop_cpu_s, **cam}))
    """
)


ROWS = {
    "default": ("demo default: emulated devices + MCAP + report", "emulated", "1", False),
    "sim": ("simulated devices (no bytes) + MCAP + report", "sim", "1", False),
    "norec": ("emulated devices, no recording", "emulated", "0", False),
    "first": ("first run (empty numba cache): default demo", "emulated", "1", True),
}


def run_row(src: str | None, devices: str, record: str, cold: bool, duration: float, seed: int) -> dict | str:
    with tempfile.TemporaryDirectory() as d:
        env = {"NUMBA_CACHE_DIR": os.path.join(d, "numba-cache")} if cold else None
        return run_child(CHILD, [str(duration), str(seed), devices, record, d], src=src, env=env)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rows", default="default,sim,norec,first", help=f"comma-separated, of {', '.join(ROWS)}")
    ap.add_argument("--baseline", default=None, help="another checkout whose src/ runs the same rows (peer rows)")
    args = ap.parse_args()
    names = [r.strip() for r in args.rows.split(",") if r.strip()]
    bad = [r for r in names if r not in ROWS]
    if bad:
        print(f"unknown row(s) {', '.join(bad)}; use {', '.join(ROWS)}", file=sys.stderr)
        return 2
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    trees = [("", here)] + ([(" [baseline]", os.path.join(args.baseline, "src"))] if args.baseline else [])
    print(f"session of {args.duration:.0f} s simulated, seed {args.seed}, one process per row\n")
    print(
        f"{'configuration':62s} {'wall s':>7s} {'(run s)':>8s} {'import s':>8s} {'report s':>8s} {'RTF':>6s} "
        f"{'RTF run':>8s} {'cpu s':>7s} {'+child s':>8s} {'peak MB':>8s} {'child MB':>8s} {'RMS cm':>7s}"
    )
    notes: list[str] = []
    paths: list[str] = []
    for key in names:
        name, devices, record, cold = ROWS[key]
        for tag, src in trees:
            r = run_row(src, devices, record, cold, args.duration, args.seed)
            if isinstance(r, str):
                print(f"{name + tag:62s} FAILED\n{r}")
                return 1
            print(
                f"{name + tag:62s} {r['total_s']:7.1f} {r['run_s']:8.1f} {r['import_s']:8.2f} {r['report_s']:8.2f} "
                f"{args.duration / r['total_s']:6.1f} {args.duration / r['run_s']:8.1f} "
                f"{r['cpu_s']:7.1f} {r.get('child_cpu_s', 0.0):8.1f} {r['rss_mb']:8.0f} "
                f"{r.get('child_mb', 0.0):8.0f} {r['rms_cm']:7.2f}"
            )
            if "loop_cpu_s" in r:
                paths.append(
                    f"{name + tag:62s} {r['loop_s']:7.1f} {r['loop_cpu_s']:9.1f} {r['wait_s']:9.2f} "
                    f"{r['loop_s'] - r['loop_cpu_s'] - r['wait_s']:9.2f} {r['busy_s']:10.1f}"
                )
            if r.get("jit"):
                j = r["jit"]
                notes.append(
                    f"{name + tag}: the session compiled {j['compiled_here']} of {j['listed']} cold kernels itself "
                    f"({j['compiled_ahead']} ahead while waiting), {j['compile_s']:.1f} s compiling, "
                    f"{j['waited_s']:.1f} s waiting for {j.get('helpers', 1)} helper(s)"
                )
    for line in notes:
        print(line)
    if paths:
        print(
            f"\nthe loop's critical path\n{'configuration':62s} {'loop s':>7s} {'thread s':>9s} {'frames s':>9s} "
            f"{'other s':>9s} {'camera s':>10s}"
        )
        for line in paths:
            print(line)
        print(
            "loop s = the session loop's wall time (after the session was built); thread s = its thread's CPU;\n"
            "frames s = its waits for camera frames; other s = the rest (the GIL, the OS); camera s = wall time spent\n"
            "making frames, on the camera's thread (one frame period each at most, or the loop waits)."
        )
    print("\nRTF = simulated seconds / wall seconds of the whole process (imports, JIT cache, report included);")
    print("import s = the imports of the session and the report's modules; report s = write_report (figures, HTML);")
    print(
        "RTF run = the session loop alone. "
        "Goals: RTF >= 20 for the default row, <= 30 s wall for the first run, peak < 400 MB."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
