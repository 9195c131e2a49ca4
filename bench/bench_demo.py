"""Real-time factor and peak memory of the simulated session (the `pacavatar demo` job).

    python bench/bench_demo.py [--duration 180] [--seed 0]

Each row is one whole session in a fresh subprocess (so JIT-cache loading and imports count, as
they do for a user, and peak RSS is that process's own), recording included unless the row says
otherwise. Rows: the default demo (real drivers over byte-exact emulators, MCAP recording), the
direct simulated devices, and the default without a recording — the latter two show what the byte
protocols and the recording cost. Goal: >= 20x real time for the default session (at the very
least 10x), peak memory < 1 GB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap

CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    t0 = time.perf_counter()
    from pacavatar.config import SessionConfig, SystemConfig
    from pacavatar.nodes.session import Session
    from pacavatar.record.report import write_report
    dur, seed, devices, record, out = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1", sys.argv[5]
    cfg = SystemConfig(session=SessionConfig(duration_s=dur, seed=seed, devices=devices))
    t1 = time.perf_counter()
    r = Session(cfg, mcap_path=(out + "/s.mcap") if record else None).run()
    t2 = time.perf_counter()
    if record:
        write_report(out + "/r.html", r)
    t3 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"import_s": t1 - t0, "run_s": t2 - t1, "report_s": t3 - t2, "total_s": t3 - t0, "rss_mb": rss,
                      "rms_cm": r.metrics.score.rms_m * 100, "within10": r.metrics.score.within_10cm_pct}))
    """
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = [("demo default: emulated devices + MCAP + report", "emulated", "1"), ("simulated devices (no bytes) + MCAP + report", "sim", "1"), ("emulated devices, no recording", "emulated", "0")]
    print(f"session of {args.duration:.0f} s simulated, seed {args.seed}, one process per row\n")
    print(f"{'configuration':50s} {'wall s':>7s} {'(run s)':>8s} {'RTF':>6s} {'RTF run':>8s} {'peak MB':>8s} {'RMS cm':>7s}")
    for name, devices, record in rows:
        with tempfile.TemporaryDirectory() as d:
            p = subprocess.run([sys.executable, "-c", CHILD, str(args.duration), str(args.seed), devices, record, d], capture_output=True, text=True)
        if p.returncode != 0:
            print(f"{name:50s} FAILED\n{p.stderr[-2000:]}")
            return 1
        r = json.loads(p.stdout.strip().splitlines()[-1])
        print(
            f"{name:50s} {r['total_s']:7.1f} {r['run_s']:8.1f} {args.duration / r['total_s']:6.1f} {args.duration / r['run_s']:8.1f} {r['rss_mb']:8.0f} {r['rms_cm']:7.2f}"
        )
    print("\nRTF = simulated seconds / wall seconds of the whole process (imports, JIT cache, report included);")
    print("RTF run = the session loop alone. Goal: RTF >= 20 (at least 10) and peak < 1024 MB for the default row.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
