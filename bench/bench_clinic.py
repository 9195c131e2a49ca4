"""``assess`` over 100 recorded sessions of one patient (goal: <= 1 s, issue 12), on the clinic
database's two backends, and what storing the estimates saves.

    python bench/bench_clinic.py [--sessions 100] [--repeat 5]

One patient with ``--sessions`` sessions, each row as ``record_session`` writes it: the effective
configuration of a default session as its settings, metrics, and the estimates of a real
assessment (a synthetic 30-s session assessed once, its values varied per session). Rows:

* ``assessment()`` in-process: the latest estimates and the trend over all the sessions, on
  SQLite (the default) and on a throwaway PostgreSQL server (``tests/_postgres.py``; the row says
  why when none can be started here). The fastest of ``--repeat`` runs, wall and CPU.
* ``pacavatar patients assess ID --json --last N`` as a command, on SQLite: what a clinician
  waits for, with the interpreter's start and the imports (the fastest of ``--repeat``); its goal
  is judged on its CPU seconds (the child's, from ``getrusage``), which a loaded machine does not
  inflate as it does the wall time.
* the peer: computing the estimates again from each session's data instead of reading the stored
  ones (``clinic.assessment.assess`` on a synthetic session, measured on 3 and multiplied by the
  session count): why the estimates are computed once, when a session is recorded.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the throwaway PostgreSQL server, and the synthetic session
sys.path.insert(0, str(ROOT / "tests" / "clinic"))

from pacavatar.clinic import db, store  # noqa: E402
from pacavatar.clinic.assessment import assess  # noqa: E402

GOAL_S = 1.0


def _synthetic(seed: int) -> Any:
    from conftest import synthetic_session  # tests/clinic/conftest.py: a CoG trace with known truth

    return synthetic_session(seed=seed, drive_s=30.0, tremor_hz=5.0, tremor_amp_m=0.004, holds=2)


def _fill(url: str, n: int, estimates: dict[str, Any]) -> None:
    from pacavatar.config import SystemConfig, to_dict

    settings = to_dict(SystemConfig())
    eng = db.open_db(url)
    store.add_patient(eng, "p1")
    t0 = dt.datetime(2026, 1, 1, 9, 0, tzinfo=dt.UTC)
    with db.session(eng) as s, s.begin():
        for i in range(n):
            est = {
                k: {**v, "value": None if v["value"] is None else v["value"] * (1 + 0.001 * i)}
                for k, v in estimates.items()
            }
            s.add(
                db.SessionRecord(
                    patient_id="p1",
                    started_at=t0 + dt.timedelta(days=i),
                    source="demo",
                    scenario="default course",
                    profile="healthy",
                    seed=i,
                    duration_s=200.0,
                    settings=settings,
                    calibration={"range_forward_m": 0.09, "range_back_m": 0.07, "dead_zone": 0.1},
                    metrics={"rms_m": 0.03, "p95_m": 0.06, "within_10cm_pct": 96.0, "collisions": 0},
                    estimates=est,
                    recording_path=f"/runs/p1/{i}/session.mcap",
                    report_path=f"/runs/p1/{i}/report.html",
                )
            )
    eng.dispose()


def _time_assessment(url: str, n: int, repeat: int) -> tuple[float, float]:
    eng = db.open_db(url)
    best = (float("inf"), float("inf"))
    try:
        for _ in range(repeat):
            w, c = time.perf_counter(), time.process_time()
            a = store.assessment(eng, "p1", last=n)
            w, c = time.perf_counter() - w, time.process_time() - c
            assert a["sessions"] == n and a["trend"]["estimates"]["rom_left_m"]["n"] == n
            best = min(best, (w, c))
    finally:
        eng.dispose()
    return best


def _time_command(url: str, n: int, repeat: int) -> tuple[float, float]:
    """(wall, CPU) seconds of the fastest run of the command, the child's CPU from getrusage."""
    import resource

    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    best = (float("inf"), float("inf"))
    for _ in range(repeat):
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "pacavatar.cli", "patients", "assess", "p1", "--json"]
            + ["--last", str(n), "--db", url],
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - t
        ru2 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if r.returncode != 0:
            raise RuntimeError(r.stderr.strip())
        best = min(best, (wall, ru2.ru_utime + ru2.ru_stime - ru.ru_utime - ru.ru_stime))
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=100, help="sessions of the patient (default 100)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per row, the fastest kept (default 5)")
    args = ap.parse_args(argv)
    if args.sessions < 3 or args.repeat < 1:
        print("bench_clinic: --sessions >= 3 and --repeat >= 1", file=sys.stderr)
        return 2
    n = args.sessions
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    # the estimates of one real assessment, the shape and size every stored session has
    t_c = time.process_time()
    per = []
    for seed in range(3):
        data = _synthetic(seed)
        t = time.process_time()
        est = assess(data, seed=seed)
        per.append(time.process_time() - t)
    estimates = {k: v.as_dict() for k, v in est.items()}
    recompute_cpu = sorted(per)[1] * n  # the median session, times the sessions
    rows: list[tuple[str, str, str, str]] = []
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench-clinic-") as tmp:
        sq = f"sqlite:///{Path(tmp) / 'clinic.db'}"
        _fill(sq, n, estimates)
        w, c = _time_assessment(sq, n, args.repeat)
        ok &= w <= GOAL_S
        rows.append(("assessment(), SQLite", f"{w * 1000:.1f}", f"{c * 1000:.1f}", "yes" if w <= GOAL_S else "NO"))
        import _postgres

        why = _postgres.unavailable()
        if why is None:
            with _postgres.PostgresServer() as server:
                pg = server.create_database("bench")
                _fill(pg, n, estimates)
                w, c = _time_assessment(pg, n, args.repeat)
            ok &= w <= GOAL_S
            name = f"assessment(), PostgreSQL {re.findall(r'[0-9.]+', server.version)[0]}"
            rows.append((name, f"{w * 1000:.1f}", f"{c * 1000:.1f}", "yes" if w <= GOAL_S else "NO"))
        else:
            rows.append(("assessment(), PostgreSQL", "—", "—", f"not run: {why}"))
        w, c = _time_command(sq, n, args.repeat)
        # The command's goal is judged on its CPU seconds: its wall on a loaded machine measures the load.
        ok &= c <= GOAL_S
        met = "yes (cpu)" if c <= GOAL_S else "NO"
        rows.append(("patients assess --json (command), SQLite", f"{w * 1000:.0f}", f"{c * 1000:.0f}", met))
    rows.append(("peer: the estimates recomputed, per session x n", "—", f"{recompute_cpu * 1000:.0f}", "—"))
    print(f"\nassess over {n} sessions of one patient (the fastest of {args.repeat})")
    print(f"goal <= {GOAL_S:g} s: wall in-process, CPU for the command\n")
    hdr = f"{'':52s} {'wall ms':>9s} {'cpu ms':>9s}  goal met"
    print(hdr)
    print("-" * len(hdr))
    for name, w_s, c_s, g in rows:
        print(f"{name:52s} {w_s:>9s} {c_s:>9s}  {g}")
    print(f"\nload average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(f"(setting up: {time.process_time() - t_c:.1f} s of CPU)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
