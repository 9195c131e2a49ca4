"""``pacavatar patients add|list|show ID|assess ID [--json]|export ID --csv`` and the two hooks the
session programs call (``check_target`` before a session, ``record_result`` after it).

A bad patient ID, an unknown patient or a database that cannot be used gives one line on stderr
and exit code 2; nothing is written then.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from pacavatar.clinic.assessment import ESTIMATE_KEYS

__all__ = ["add_db_arguments", "check_target", "main", "record_result"]

EXIT_BAD_INPUT = 2


def _bad(msg: str) -> int:
    print(f"pacavatar: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def add_db_arguments(p: argparse.ArgumentParser, patient: bool = True) -> None:
    """``--patient ID`` and ``--db URL`` for a program that records sessions."""
    if patient:
        p.add_argument(
            "--patient", default=None, metavar="ID", help="record the session for this patient in the clinic database"
        )
    p.add_argument(
        "--db",
        default=None,
        metavar="URL",
        # not db.default_url(): the database module imports SQLAlchemy, which a program that records nothing
        # (pacavatar demo without --patient) need not load
        help="clinic database, any SQLAlchemy URL (default sqlite:///$XDG_DATA_HOME/pacavatar/clinic.db, "
        "~/.local/share when unset)",
    )


def check_target(db_url: str | None, patient_id: str) -> str | None:
    """Before a session: the error line when it could not be recorded (bad ID, bad database)."""
    from pacavatar.clinic import db
    from pacavatar.clinic.store import PatientError, check_patient_id

    try:
        check_patient_id(patient_id)
        db.open_db(db_url).dispose()
    except (db.DbError, PatientError) as exc:
        return str(exc)
    return None


def record_result(
    db_url: str | None,
    patient_id: str,
    result: Any,
    report_path: Any = None,
    source: str = "demo",
    model_dir: Any = None,
) -> str:
    """After a session: record a ``SessionResult``; returns the line to print."""
    import datetime as dt

    from pacavatar.clinic import db
    from pacavatar.clinic.store import record_session

    wall = float(getattr(result, "wall_s", 0.0) or 0.0)
    sid = record_session(
        db_url,
        patient_id,
        metrics=result.metrics,
        mcap_path=result.mcap_path,
        config=result.config,
        report_path=report_path,
        model_dir=model_dir,
        source=source,
        started_at=db.utcnow() - dt.timedelta(seconds=wall),  # the session started when it began running
    )
    return f"patient:   {patient_id}, session {sid} in {db.shown_url(db_url)}"


def _fmt(e: dict[str, Any]) -> str:
    v = e.get("value")
    if v is None:
        return e.get("note", "—") or "—"
    unit = e.get("unit", "")
    lo, hi = (e.get("ci95") or [None, None])[:2]
    scale, u = (100.0, "cm") if unit == "m" else (1.0, unit)
    ci = f" [{lo * scale:.3g}, {hi * scale:.3g}]" if lo is not None and hi is not None else ""
    return f"{v * scale:.3g}{ci} {u}"


def _parser() -> argparse.ArgumentParser:
    from pacavatar.clinic import db

    p = argparse.ArgumentParser(
        prog="pacavatar patients",
        description="Patients and their sessions in the clinic database.",
        epilog=f"The database is {db.default_url()} unless --db names another "
        "(created on first use; $XDG_DATA_HOME moves the default).",
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("add", help="add a patient")
    a.add_argument("id")
    a.add_argument("--name", default="")
    a.add_argument("--notes", default="")
    sub.add_parser("list", help="list the patients")
    s = sub.add_parser("show", help="a patient's sessions")
    s.add_argument("id")
    s2 = sub.add_parser("assess", help="the latest ability estimates and their trend")
    s2.add_argument("id")
    s2.add_argument("--json", action="store_true", help="print JSON")
    s2.add_argument("--last", type=int, default=10, metavar="N", help="sessions in the trend (default 10)")
    e = sub.add_parser("export", help="export a patient's sessions")
    e.add_argument("id")
    e.add_argument("--csv", action="store_true", required=True, help="CSV, one row per session")
    e.add_argument("--out", default=None, metavar="FILE", help="write to FILE (default: standard output)")
    add_db_arguments(p, patient=False)
    for sp in (a, s, s2, e, sub.choices["list"]):  # --db also after the sub-command
        sp.add_argument("--db", default=argparse.SUPPRESS, metavar="URL", help="clinic database URL")
    return p


def main(argv: list[str] | None = None) -> int:
    from pacavatar.clinic import db, store

    args = _parser().parse_args(argv)
    if args.cmd == "assess" and args.last < 1:
        return _bad("--last must be >= 1")
    try:
        engine = db.open_db(args.db)
    except db.DbError as exc:
        return _bad(str(exc))
    try:
        if args.cmd == "add":
            store.add_patient(engine, args.id, name=args.name, notes=args.notes)
            print(f"added patient {args.id}")
        elif args.cmd == "list":
            rows = store.list_patients(engine)
            print(f"{'ID':16s} {'name':24s} {'sessions':>8s}  last session")
            for p, n, last in rows:
                print(f"{p.id:16s} {p.name[:24]:24s} {n:8d}  {last.isoformat(timespec='seconds') if last else '—'}")
        elif args.cmd == "show":
            p = store.get_patient(engine, args.id)
            print(f"patient {p.id}" + (f" ({p.name})" if p.name else "") + (f": {p.notes}" if p.notes else ""))
            print(
                f"{'session':>7s}  {'when':19s}  {'source':10s} {'profile':18s} {'dur s':>6s} {'RMS cm':>6s}  recording"
            )
            for r in store.patient_sessions(engine, args.id):
                rms = (r.metrics or {}).get("rms_m")
                rms_s = f"{rms * 100:6.1f}" if isinstance(rms, (int, float)) else "     —"
                when = r.started_at.isoformat(timespec="seconds")[:19]
                row = f"{r.id:7d}  {when}  {r.source:10s} {r.profile[:18]:18s} {r.duration_s:6.0f} {rms_s}"
                print(f"{row}  {r.recording_path}")
        elif args.cmd == "assess":
            a = store.assessment(engine, args.id, last=args.last)
            if args.json:
                print(json.dumps(a, indent=1))
            else:
                latest = a["latest"]
                print(f"patient {args.id}: {a['sessions']} session(s) in the trend; latest session {latest['session']}")
                trend = a["trend"].get("estimates", {}) if a["trend"] else {}
                for k in (*ESTIMATE_KEYS, "steering_consistency"):
                    t = trend.get(k, {})
                    tv = t.get("value")
                    ts = "" if tv is None else f"   trend {tv:+.3g} {t['unit']}"
                    print(f"  {k:22s} {_fmt(latest['estimates'][k])}{ts}")
        elif args.cmd == "export":
            text = store.export_csv(engine, args.id)
            if args.out:
                import os
                import tempfile
                from pathlib import Path

                out = Path(args.out)
                fd, tmp = tempfile.mkstemp(dir=out.parent if str(out.parent) else ".", prefix=out.name, suffix=".part")
                with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                    fh.write(text)
                os.replace(tmp, out)
            else:
                sys.stdout.write(text)
    except store.PatientError as exc:
        return _bad(str(exc))
    finally:
        engine.dispose()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
