"""The clinic database on a real PostgreSQL server (issue 12: "a clinic can point ``--db`` at
PostgreSQL"): the migrations from empty (from an older revision: test_db.py, on both databases),
a database that is not ours left untouched, recording sessions with their estimates, two processes
recording at once (both migrating a new database), ``patients assess --json``, ``export --csv``
and the web view's pages.

The server is a throwaway one (``tests/_postgres.py``), started once per test session on
127.0.0.1; each test gets a new empty database on it. Where no PostgreSQL server binaries are
installed these tests skip, saying so; in CI they fail instead (``conftest.postgres``).
"""

import datetime as dt
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import inspect, text

from pacavatar.clinic import db, store
from pacavatar.clinic.assessment import ESTIMATE_KEYS
from pacavatar.clinic.cli import main as patients_main

SRC = str(Path(__file__).resolve().parents[2] / "src")


def test_a_new_database_is_migrated_from_empty_to_the_newest_schema(pg_url):
    eng = db.open_db(pg_url)
    assert eng.dialect.name == "postgresql" and db._current_revision(eng)[0] == db.HEAD
    insp = inspect(eng)
    assert set(insp.get_table_names()) == {"alembic_version", "patients", "sessions"}
    cols = {c["name"]: c for c in insp.get_columns("sessions")}
    assert {c.name for c in db.SessionRecord.__table__.columns} == set(cols)
    assert cols["started_at"]["type"].timezone  # timestamptz: the instant is kept
    assert "ix_sessions_patient_started" in {i["name"] for i in insp.get_indexes("sessions")}
    eng.dispose()
    eng = db.open_db(pg_url)  # a second opening changes nothing
    assert db._current_revision(eng)[0] == db.HEAD
    eng.dispose()


@pytest.mark.parametrize("kind", ["foreign tables", "unknown revision"])
def test_a_database_that_is_not_ours_gives_one_line_and_exit_2_and_is_left_untouched(pg_url, kind, capsys):
    eng = db._engine(pg_url)
    if kind == "foreign tables":
        with eng.begin() as c:
            c.execute(text("CREATE TABLE invoices (id SERIAL PRIMARY KEY, amount REAL)"))
            c.execute(text("INSERT INTO invoices (amount) VALUES (12.5)"))
    else:
        db.upgrade(eng)
        with eng.begin() as c:
            c.execute(text("UPDATE alembic_version SET version_num = '0099'"))

    def snapshot():
        with eng.connect() as c:
            tables = sorted(inspect(c).get_table_names())
            return tables, [c.execute(text(f"SELECT * FROM {t} ORDER BY 1")).all() for t in tables]

    before = snapshot()
    with pytest.raises(db.DbError):
        db.open_db(pg_url)
    assert patients_main(["list", "--db", pg_url]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pacavatar: error:")
    assert snapshot() == before
    eng.dispose()


def test_an_unreachable_server_is_one_line_exit_2_and_the_password_is_not_printed(postgres, capsys):
    import _postgres

    bad = postgres.url().replace(f":{postgres.port}/", f":{_postgres._free_port()}/")
    assert patients_main(["list", "--db", bad]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot use the database" in err and postgres.password not in err
    wrong = postgres.url().replace(postgres.password, "not-the-password")
    assert patients_main(["list", "--db", wrong]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not-the-password" not in err


def test_sessions_recorded_then_assessed_and_exported_as_on_sqlite(pg_url, tmp_path, make_session, capsys):
    """Three sessions recorded in PostgreSQL (estimates computed once, stored) read back exactly as
    written: the same rows copied into SQLite give the same ``assess --json`` (estimates, CIs,
    units, trend) and the same CSV, so the backend changes nothing a clinician sees."""
    t0 = dt.datetime(2026, 4, 1, 9, 0, tzinfo=dt.UTC)
    for i, (tremor_hz, amp) in enumerate([(0.0, 0.0), (5.0, 0.004), (5.5, 0.006)]):
        data = make_session(seed=i, drive_s=30.0, tremor_hz=tremor_hz, tremor_amp_m=amp, holds=2)
        cfg = {"session": {"seed": i, "duration_s": 60.0, "profile": "synthetic"}}
        store.record_session(pg_url, "p1", data=data, config=cfg, started_at=t0 + dt.timedelta(days=7 * i))
    sq_url = f"sqlite:///{tmp_path / 'c.db'}"
    pg, sq = db.open_db(pg_url), db.open_db(sq_url)
    with db.session(pg) as a, db.session(sq) as b, b.begin():
        for obj in [a.get(db.Patient, "p1"), *store.patient_sessions(pg, "p1")]:
            b.merge(obj)
    pg.dispose()
    sq.dispose()
    outs = []
    for u in (pg_url, sq_url):
        assert patients_main(["assess", "p1", "--json", "--db", u]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    js = outs[0]
    assert js == outs[1]
    assert js["sessions"] == 3 and js["latest"]["started_at"] == (t0 + dt.timedelta(days=14)).isoformat()
    for k in ESTIMATE_KEYS:
        e = js["latest"]["estimates"][k]
        assert set(e) >= {"value", "ci95", "unit"} and e["value"] is not None, k
        assert e["ci95"][0] <= e["value"] <= e["ci95"][1], k
    assert js["latest"]["estimates"]["tremor_hz"]["value"] == pytest.approx(5.5, abs=0.5)
    assert js["latest"]["estimates"]["rom_forward_m"]["value"] == pytest.approx(0.09, rel=0.1)
    assert js["trend"]["estimates"]["rom_left_m"]["n"] == 3
    assert js["trend"]["estimates"]["tremor_hz"]["values"][0] is None  # session 1: no tremor, stored as such
    csvs = []
    for u in (pg_url, sq_url):
        assert patients_main(["export", "p1", "--csv", "--db", u]) == 0
        csvs.append(capsys.readouterr().out.splitlines())
    assert csvs[0] == csvs[1] and len(csvs[0]) == 4 and "reaction_time_s_lo" in csvs[0][0].split(",")


RACE = """
import sys, time
from pathlib import Path
from pacavatar.clinic import db, store
url, me, folder = sys.argv[1], sys.argv[2], Path(sys.argv[3])
(folder / f"ready-{me}").touch()
while not (folder / "go").exists():  # every process is imported and waiting: they start together
    time.sleep(0.002)
db.open_db(url).dispose()  # the database is new: each finds it empty and migrates it
for i in range(8):
    store.record_session(url, "both", config={"session": {"seed": i}}, source=me)  # a new patient, at once
    store.record_session(url, me, config={"session": {"seed": i}}, source=me)
"""


@pytest.mark.slow  # three interpreters importing SQLAlchemy and the clinic
def test_three_processes_migrate_a_new_database_and_record_at_once(pg_url, tmp_path):
    """The processes start together on an empty database: all migrate it at once, all add the same
    new patient at once, then record side by side; every row goes in and nothing fails."""
    import time

    env = {**os.environ, "PYTHONPATH": SRC}
    names = ("a", "b", "c")
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACE, pg_url, me, str(tmp_path)], env=env, stderr=subprocess.PIPE, text=True
        )
        for me in names
    ]
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready-{me}").exists() for me in names) and time.monotonic() < deadline:
        assert all(p.poll() is None for p in procs), [p.communicate()[1] for p in procs if p.poll() is not None]
        time.sleep(0.01)
    (tmp_path / "go").touch()
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    eng = db.open_db(pg_url)
    assert all(len(store.patient_sessions(eng, me)) == 8 for me in names)
    both = store.patient_sessions(eng, "both")
    assert len(both) == 24 and {r.source for r in both} == set(names)
    eng.dispose()


def test_the_web_view_reads_postgresql(pg_url, tmp_path):
    from fastapi.testclient import TestClient

    from pacavatar.clinic import web

    eng = db.open_db(pg_url)
    store.add_patient(eng, "p1", name="Ana")
    report = tmp_path / "report.html"
    report.write_text("<html><body><h1 id=rep>Session report</h1></body></html>")
    t0 = dt.datetime(2026, 3, 2, 9, 0, tzinfo=dt.UTC)
    with db.session(eng) as s, s.begin():
        for i in range(4):
            est = {k: {"value": 0.05 + 0.002 * i, "ci95": [0.045, 0.06], "unit": "m"} for k in ESTIMATE_KEYS}
            s.add(
                db.SessionRecord(
                    patient_id="p1",
                    started_at=t0 + dt.timedelta(days=7 * i),
                    settings={},
                    calibration={},
                    metrics={"rms_m": 0.03},
                    estimates=est,
                    report_path=str(report),
                )
            )
    c = TestClient(web.create_app(eng))
    assert "p1" in c.get("/").text
    r = c.get("/patients/p1")
    assert r.status_code == 200 and r.text.count("<svg") == len(web.PLOT_KEYS)
    assert "@media print" in c.get("/patients/p1/summary").text
    sid = store.patient_sessions(eng, "p1")[-1].id
    assert "Session report" in c.get(f"/sessions/{sid}/report").text
    js = c.get("/api/patients/p1/assess").json()
    assert js["latest"]["estimates"]["rom_left_m"]["value"] == pytest.approx(0.056)
    assert js["trend"]["estimates"]["rom_left_m"]["value"] == pytest.approx(0.002)
    eng.dispose()
