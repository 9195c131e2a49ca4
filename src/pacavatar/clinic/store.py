"""Patients and sessions in the clinic database: what the CLI, the web view and the session
programs call.

``record_session(db_url, patient_id, ...)`` is the one entry point a program that ran a session
calls to record it (``demo``; ``watch``, ``operator`` and ``experiment`` through ``clinic/hooks.py``):
it computes the ability estimates once, from the session's metrics or its recording, and
stores them with who, when, scenario, settings, calibration, metrics and the paths.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from pacavatar.clinic import db
from pacavatar.clinic.assessment import (
    ESTIMATE_KEYS,
    EXTRA_KEYS,
    UNITS,
    Estimate,
    SessionData,
    assess,
)

__all__ = [
    "PatientError",
    "add_patient",
    "assessment",
    "calibration_dict",
    "export_csv",
    "list_patients",
    "metrics_dict",
    "patient_sessions",
    "record_session",
]


class PatientError(ValueError):
    """An unknown or malformed patient ID; one line."""


def check_patient_id(pid: str) -> str:
    if not isinstance(pid, str) or not db.PATIENT_ID_RE.match(pid):
        raise PatientError(
            f"patient ID {pid!r} must be 1-64 letters, digits, '.', '_' or '-', starting with a letter or digit"
        )
    return pid


def add_patient(engine: Any, pid: str, name: str = "", notes: str = "", exist_ok: bool = False) -> bool:
    """Add a patient; False when it was there already (and ``exist_ok``)."""
    check_patient_id(pid)
    try:
        with db.session(engine) as s, s.begin():
            if s.get(db.Patient, pid) is not None:
                if exist_ok:
                    return False
                raise PatientError(f"patient {pid!r} exists already")
            s.add(db.Patient(id=pid, name=name, notes=notes, created_at=db.utcnow()))
    except IntegrityError:
        # Another program added the same patient between the look-up and the insert (two sessions
        # of a new patient recording at once, on a server database).
        if exist_ok:
            return False
        raise PatientError(f"patient {pid!r} exists already") from None
    return True


def get_patient(engine: Any, pid: str) -> db.Patient:
    check_patient_id(pid)
    with db.session(engine) as s:
        p = s.get(db.Patient, pid)
        if p is None:
            raise PatientError(f"no patient {pid!r} (pacavatar patients add {pid})")
        return p


def list_patients(engine: Any) -> list[tuple[db.Patient, int, dt.datetime | None]]:
    """(patient, number of sessions, last session time), by ID."""
    q = (
        select(db.Patient, func.count(db.SessionRecord.id), func.max(db.SessionRecord.started_at))
        .outerjoin(db.SessionRecord, db.SessionRecord.patient_id == db.Patient.id)
        .group_by(db.Patient.id)
        .order_by(db.Patient.id)
    )
    with db.session(engine) as s:
        return [(p, int(n), last) for p, n, last in s.execute(q).all()]


def patient_sessions(engine: Any, pid: str, last: int | None = None) -> list[db.SessionRecord]:
    """A patient's sessions, oldest first (the ``last`` most recent when given): one query."""
    get_patient(engine, pid)
    q = select(db.SessionRecord).where(db.SessionRecord.patient_id == pid)
    q = q.order_by(db.SessionRecord.started_at.desc(), db.SessionRecord.id.desc())
    if last is not None:
        q = q.limit(last)
    with db.session(engine) as s:
        rows = list(s.scalars(q).all())
    return rows[::-1]


def get_session(engine: Any, session_id: int) -> db.SessionRecord | None:
    with db.session(engine) as s:
        return s.get(db.SessionRecord, session_id)


# -- recording a session ------------------------------------------------------------------------------
def _jsonable(v: Any) -> Any:
    if is_dataclass(v) and not isinstance(v, type):
        return _jsonable(asdict(v))
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return str(v)


def metrics_dict(metrics: Any) -> dict[str, Any]:
    """The line-tracing score and counts of a ``SessionMetrics`` as plain JSON."""
    out: dict[str, Any] = {}
    score = getattr(metrics, "score", None)
    if score is not None:
        out.update(_jsonable(score.as_dict() if hasattr(score, "as_dict") else score))
    for name in ("mean_speed_mps", "progress_laps"):
        v = getattr(score, name, None) if score is not None else None
        if v is not None:
            out[name] = _jsonable(v)
    out["collisions"] = int(getattr(metrics, "collisions", 0))
    return out


def calibration_dict(metrics: Any) -> dict[str, Any]:
    """The operator's calibration (the last ``operator.calibrated`` event), plain JSON."""
    for e in reversed(getattr(metrics, "events", [])):
        if e.kind == "operator.calibrated":
            return _jsonable(e.data or {})
    return {}


def _estimates_json(est: dict[str, Estimate]) -> dict[str, Any]:
    return {k: est[k].as_dict() for k in (*ESTIMATE_KEYS, *EXTRA_KEYS) if k in est}


def record_session(
    db_url: str | None,
    patient_id: str,
    *,
    metrics: Any = None,
    mcap_path: str | Path | None = None,
    config: Any = None,
    report_path: str | Path | None = None,
    model_dir: str | Path | None = None,
    source: str = "demo",
    started_at: dt.datetime | None = None,
    data: SessionData | None = None,
    create_patient: bool = True,
) -> int:
    """Record one finished session for ``patient_id`` and return its session ID.

    The estimates are computed here, once, from ``data`` or else ``metrics`` (a
    ``SessionMetrics``) or else the recording at ``mcap_path``. ``config`` is the effective
    ``SystemConfig`` (or its dict). A new patient ID is added unless ``create_patient`` is False.
    Raises ``db.DbError`` / ``PatientError`` (one line) on a bad database or ID.
    """
    from pacavatar.config import to_dict

    check_patient_id(patient_id)
    engine = db.open_db(db_url)
    try:
        if create_patient:
            add_patient(engine, patient_id, exist_ok=True)
        else:
            get_patient(engine, patient_id)
        settings = to_dict(config) if config is not None and is_dataclass(config) else dict(config or {})
        sess = settings.get("session", {})
        rate = float(sess.get("mat_rate_hz", 100.0))
        settle = float(sess.get("calib_settle_fraction", 0.45))
        if data is None:
            if metrics is not None:
                data = SessionData.from_metrics(metrics, mat_rate_hz=rate)
            elif mcap_path is not None:
                data = SessionData.from_mcap(mcap_path, mat_rate_hz=rate)
        est = assess(data, settle_fraction=settle, seed=int(sess.get("seed", 0) or 0)) if data is not None else {}
        rec = db.SessionRecord(
            patient_id=patient_id,
            started_at=started_at or db.utcnow(),
            source=source,
            scenario=str(sess.get("scenario", "") or "default course"),
            profile=str(sess.get("profile", "")),
            seed=sess.get("seed"),
            duration_s=float(sess.get("duration_s", 0.0) or 0.0),
            settings=_jsonable(settings),
            calibration=calibration_dict(metrics)
            if metrics is not None
            else _jsonable(data.calibration if data else {}),
            metrics=metrics_dict(metrics) if metrics is not None else {},
            estimates=_estimates_json(est) if est else None,
            recording_path=str(Path(mcap_path).resolve()) if mcap_path else "",
            report_path=str(Path(report_path).resolve()) if report_path else "",
            model_dir=str(Path(model_dir).resolve()) if model_dir else "",
        )
        with db.session(engine) as s, s.begin():
            s.add(rec)
            s.flush()
            sid = int(rec.id)
        return sid
    finally:
        engine.dispose()


# -- assessment over sessions -------------------------------------------------------------------------
def _t975(df: int) -> float:
    """The 97.5 % quantile of Student's t: tabulated for 1-6 degrees of freedom, else the
    Cornish-Fisher expansion about the normal quantile (error < 3e-3); ``assess`` runs
    without importing scipy."""
    exact = {1: 12.7062, 2: 4.3027, 3: 3.1824, 4: 2.7764, 5: 2.5706, 6: 2.4469}
    if df in exact:
        return exact[df]
    z, v = 1.959964, float(df)
    return (
        z
        + (z**3 + z) / (4 * v)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
    )


def _trend(values: list[float | None]) -> dict[str, Any]:
    """Least-squares slope per session over the sessions that have a value, with its 95 % CI
    (Student t on n - 2 degrees of freedom)."""
    x = np.array([i for i, v in enumerate(values) if v is not None], dtype=float)
    y = np.array([v for v in values if v is not None], dtype=float)
    n = len(y)
    if n < 3 or np.ptp(x) == 0:
        return {"value": None, "ci95": [None, None], "n": int(n)}
    xc = x - x.mean()
    sxx = float(xc @ xc)
    slope = float(xc @ (y - y.mean())) / sxx
    resid = y - y.mean() - slope * xc
    se = math.sqrt(float(resid @ resid) / (n - 2) / sxx)
    t = _t975(n - 2)

    def f(v: float) -> float | None:
        return float(f"{v:.6g}") if math.isfinite(v) else None

    return {"value": f(slope), "ci95": [f(slope - t * se), f(slope + t * se)], "n": int(n)}


def _estimate_rows(engine: Any, pid: str, last: int) -> list[Any]:
    """(id, started_at, estimates) of the ``last`` sessions, oldest first: one indexed query that
    reads nothing else (the stored estimates are all ``assess`` needs)."""
    get_patient(engine, pid)
    R = db.SessionRecord
    q = (
        select(R.id, R.started_at, R.estimates)
        .where(R.patient_id == pid)
        .order_by(R.started_at.desc(), R.id.desc())
        .limit(last)
    )
    with engine.connect() as conn:
        rows = conn.execute(q).all()
    return rows[::-1]


def assessment(engine: Any, pid: str, last: int = 10) -> dict[str, Any]:
    """The latest session's estimates and the trend over the ``last`` sessions (one query)."""
    rows = _estimate_rows(engine, pid, last)
    out: dict[str, Any] = {"patient": pid, "sessions": len(rows)}
    empty = {k: {"value": None, "ci95": [None, None], "unit": UNITS[k], "note": "no session"} for k in ESTIMATE_KEYS}
    if not rows:
        out["latest"] = {"session": None, "estimates": empty}
        out["trend"] = {}
        return out
    latest = rows[-1]
    est = latest.estimates or {}
    out["latest"] = {
        "session": latest.id,
        "started_at": latest.started_at.isoformat(),
        "estimates": {
            k: est.get(
                k,
                {
                    "value": None,
                    "ci95": [None, None],
                    "unit": UNITS[k],
                    "note": "not estimated (none stored for this session)",
                },
            )
            for k in (*ESTIMATE_KEYS, *EXTRA_KEYS)
        },
    }
    trend: dict[str, Any] = {}
    for k in (*ESTIMATE_KEYS, *EXTRA_KEYS):
        vals = [((r.estimates or {}).get(k) or {}).get("value") for r in rows]
        t = _trend(vals)
        trend[k] = {"value": t["value"], "ci95": t["ci95"], "unit": f"{UNITS[k]}/session", "n": t["n"], "values": vals}
    out["trend"] = {"sessions": [r.id for r in rows], "estimates": trend}
    return out


CSV_METRICS = (
    "rms_m",
    "p95_m",
    "within_10cm_pct",
    "departures",
    "completion_time_s",
    "progress_pct",
    "collisions",
    "distance_m",
    "mean_speed_mps",
    "progress_laps",
)


def export_csv(engine: Any, pid: str) -> str:
    """One row per session: when, what, the metrics, and each estimate with its CI."""
    rows = patient_sessions(engine, pid)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = (*ESTIMATE_KEYS, *EXTRA_KEYS)
    head = ["patient", "session", "started_at", "source", "scenario", "profile", "seed", "duration_s", *CSV_METRICS]
    for k in keys:
        head += [k, f"{k}_lo", f"{k}_hi"]
    head += ["recording", "report", "model_dir"]
    w.writerow(head)
    for r in rows:
        m = r.metrics or {}
        line = [pid, r.id, r.started_at.isoformat(), r.source, r.scenario, r.profile, r.seed, r.duration_s]
        line += [m.get(c) for c in CSV_METRICS]
        for k in keys:
            e = (r.estimates or {}).get(k) or {}
            ci = e.get("ci95") or [None, None]
            line += [e.get("value"), ci[0], ci[1]]
        line += [r.recording_path, r.report_path, r.model_dir]
        w.writerow(["" if v is None else v for v in line])
    return buf.getvalue()
