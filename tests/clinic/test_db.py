"""The clinic database: migrations from an older schema, damaged databases, concurrent writers,
the assess query over a long history, CSV export and the ``patients`` command."""

import datetime as dt
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import text

from pacavatar.clinic import db, store
from pacavatar.clinic.assessment import ESTIMATE_KEYS
from pacavatar.clinic.cli import main as patients_main

SRC = str(Path(__file__).resolve().parents[2] / "src")


def url(tmp_path, name="c.db"):
    return f"sqlite:///{tmp_path / name}"


def test_created_on_first_use_at_the_newest_schema(tmp_path):
    eng = db.open_db(url(tmp_path, "sub/new.db"))
    assert db._current_revision(eng)[0] == db.HEAD
    with eng.connect() as c:
        assert c.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert c.execute(text("PRAGMA busy_timeout")).scalar() == db.BUSY_TIMEOUT_MS
    eng.dispose()


def test_default_url_is_under_the_data_folder(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert db.default_url() == f"sqlite:///{tmp_path / 'xdg' / 'pacavatar' / 'clinic.db'}"
    with pytest.raises(SystemExit):
        patients_main(["--help"])
    assert str(tmp_path / "xdg" / "pacavatar" / "clinic.db") in capsys.readouterr().out.replace("\n", "")


def test_a_database_at_migration_1_with_data_is_migrated(any_db_url):
    u = any_db_url
    eng = db._engine(u)
    db.upgrade(eng, "0001")
    now = dt.datetime(2026, 1, 5, 10, 0, tzinfo=dt.UTC)
    with eng.begin() as c:
        c.execute(text("INSERT INTO patients (id, name, notes, created_at) VALUES ('p7', 'Ana', '', :t)"), {"t": now})
        c.execute(
            text(
                "INSERT INTO sessions (patient_id, started_at, source, scenario, profile, seed, duration_s, settings,"
                " calibration, metrics, recording_path, report_path)"
                " VALUES ('p7', :t, 'demo', 'default course', 'healthy', 3, 60, '{}', '{}', :m,"
                " '/r/s.mcap', '/r/report.html')"
            ),
            {"t": now, "m": json.dumps({"rms_m": 0.04})},
        )
    assert db._current_revision(eng)[0] == "0001"
    cols = {c["name"] for c in __import__("sqlalchemy").inspect(eng).get_columns("sessions")}
    assert "estimates" not in cols
    eng.dispose()
    eng = db.open_db(u)  # migrates 0001 -> head
    assert db._current_revision(eng)[0] == db.HEAD
    rows = store.patient_sessions(eng, "p7")
    assert len(rows) == 1 and rows[0].metrics == {"rms_m": 0.04} and rows[0].recording_path == "/r/s.mcap"
    assert rows[0].started_at == now
    assert rows[0].estimates is None and rows[0].model_dir == ""
    a = store.assessment(eng, "p7")
    assert a["latest"]["estimates"]["rom_forward_m"]["value"] is None
    assert "not estimated" in a["latest"]["estimates"]["rom_forward_m"]["note"]
    # and new sessions go in beside the old one
    store.record_session(u, "p7", config={"session": {"seed": 1}}, source="test")
    assert len(store.patient_sessions(eng, "p7")) == 2
    eng.dispose()


def _damaged(tmp_path, kind):
    path = tmp_path / "bad.db"
    if kind == "not sqlite":
        path.write_bytes(b"these are a clinician's notes, not a database\n" * 100)
    elif kind == "truncated":
        eng = db.open_db(f"sqlite:///{path}")
        for i in range(40):
            store.add_patient(eng, f"p{i}", name="x" * 500)
        eng.dispose()
        with db._engine(f"sqlite:///{path}").connect() as c:
            c.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
        for side in ("-wal", "-shm"):
            Path(str(path) + side).unlink(missing_ok=True)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "wrong schema":
        import sqlite3

        con = sqlite3.connect(path)
        con.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY, amount REAL)")
        con.execute("INSERT INTO invoices (amount) VALUES (12.5)")
        con.commit()
        con.close()
    elif kind == "unknown revision":
        eng = db.open_db(f"sqlite:///{path}")
        with eng.begin() as c:
            c.execute(text("UPDATE alembic_version SET version_num = '0099'"))
        eng.dispose()
        for side in ("-wal", "-shm"):
            Path(str(path) + side).unlink(missing_ok=True)
    return path


@pytest.mark.parametrize("kind", ["not sqlite", "truncated", "wrong schema", "unknown revision"])
def test_a_damaged_database_gives_one_line_and_exit_2_and_is_left_untouched(tmp_path, kind, capsys):
    path = _damaged(tmp_path, kind)
    before = path.read_bytes()
    with pytest.raises(db.DbError):
        db.open_db(f"sqlite:///{path}")
    rc = patients_main(["list", "--db", f"sqlite:///{path}"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("pacavatar: error:")
    assert path.read_bytes() == before


def test_two_processes_record_at_once(tmp_path):
    u = url(tmp_path)  # not created beforehand: both processes may create and migrate it at once
    script = (
        "import sys\nfrom pacavatar.clinic import store\n"
        "for i in range(12):\n"
        "    store.record_session(sys.argv[1], sys.argv[2], config={'session': {'seed': i}}, source='test')\n"
    )
    env = {**os.environ, "PYTHONPATH": SRC}
    procs = [
        subprocess.Popen([sys.executable, "-c", script, u, pid], env=env, stderr=subprocess.PIPE, text=True)
        for pid in ("a", "b")
    ]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    eng = db.open_db(u)
    assert len(store.patient_sessions(eng, "a")) == 12 and len(store.patient_sessions(eng, "b")) == 12
    eng.dispose()


def test_a_patient_added_meanwhile_by_another_program(tmp_path, monkeypatch):
    """Two sessions of a new patient recording at once: the other program inserts the patient
    between this one's look-up and its insert; ``exist_ok`` then means "there already", not a
    failed recording (on PostgreSQL the insert raises the unique-key violation)."""
    eng = db.open_db(url(tmp_path))
    store.add_patient(eng, "p1")
    real = db.session

    def blind(engine):  # a look-up that ran just before the other program's insert
        s = real(engine)
        s.get = lambda *a, **k: None
        return s

    monkeypatch.setattr(db, "session", blind)
    assert store.add_patient(eng, "p1", exist_ok=True) is False
    with pytest.raises(store.PatientError, match="exists already"):
        store.add_patient(eng, "p1")
    eng.dispose()


def _fake_estimates(i):
    return {
        k: {"value": 0.05 + 0.001 * i, "ci95": [0.04 + 0.001 * i, 0.06 + 0.001 * i], "unit": "m"} for k in ESTIMATE_KEYS
    }


def test_assess_over_100_sessions_is_one_query_under_a_second(tmp_path):
    u = url(tmp_path)
    eng = db.open_db(u)
    store.add_patient(eng, "p1")
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    with db.session(eng) as s, s.begin():
        for i in range(100):
            s.add(
                db.SessionRecord(
                    patient_id="p1",
                    started_at=t0 + dt.timedelta(days=i),
                    settings={},
                    calibration={},
                    metrics={},
                    estimates=_fake_estimates(i),
                )
            )
    t = time.perf_counter()
    a = store.assessment(eng, "p1", last=100)
    wall = time.perf_counter() - t
    assert wall < 1.0
    assert a["sessions"] == 100 and a["latest"]["estimates"]["rom_back_m"]["value"] == pytest.approx(0.149)
    tr = a["trend"]["estimates"]["rom_back_m"]
    assert tr["value"] == pytest.approx(0.001) and tr["ci95"][0] <= 0.001 <= tr["ci95"][1]
    eng.dispose()


def test_patients_command(tmp_path, capsys):
    u = url(tmp_path)
    assert patients_main(["add", "p1", "--name", "Ana", "--db", u]) == 0
    assert patients_main(["add", "p1", "--db", u]) == 2
    assert patients_main(["add", "bad id!", "--db", u]) == 2
    assert patients_main(["show", "nobody", "--db", u]) == 2
    capsys.readouterr()
    eng = db.open_db(u)
    t0 = dt.datetime(2026, 2, 1, tzinfo=dt.UTC)
    with db.session(eng) as s, s.begin():
        for i in range(3):
            s.add(
                db.SessionRecord(
                    patient_id="p1",
                    started_at=t0 + dt.timedelta(days=7 * i),
                    settings={},
                    calibration={},
                    metrics={"rms_m": 0.03},
                    estimates=_fake_estimates(i),
                )
            )
    eng.dispose()
    assert patients_main(["list", "--db", u]) == 0
    assert "Ana" in capsys.readouterr().out
    assert patients_main(["show", "p1", "--db", u]) == 0
    show = capsys.readouterr().out.splitlines()
    assert show[0] == "patient p1 (Ana)" and len(show) == 2 + 3 and all("3.0" in line for line in show[2:])
    assert patients_main(["assess", "p1", "--json", "--db", u]) == 0
    js = json.loads(capsys.readouterr().out)
    for k in ESTIMATE_KEYS:
        e = js["latest"]["estimates"][k]
        assert set(e) >= {"value", "ci95", "unit"}
    out = tmp_path / "p1.csv"
    assert patients_main(["export", "p1", "--csv", "--out", str(out), "--db", u]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 4 and "rom_forward_m_lo" in lines[0].split(",")
    assert patients_main(["export", "p1", "--csv", "--db", u]) == 0
    assert capsys.readouterr().out.splitlines() == lines


def test_the_t_quantile_of_the_trend_ci():
    from scipy.stats import t

    from pacavatar.clinic.store import _t975

    assert max(abs(_t975(d) - t.ppf(0.975, d)) for d in range(1, 300)) < 3e-3


def test_times_come_back_timezone_aware_in_utc(tmp_path):
    """SQLite has no time zone type: a UTC-aware time must not come back naive (and a time given
    in another zone is stored as the same instant, in UTC, so the sessions still sort by time)."""
    u = url(tmp_path)
    eng = db.open_db(u)
    store.add_patient(eng, "p1")
    cet = dt.timezone(dt.timedelta(hours=1))
    t_utc = dt.datetime(2026, 3, 1, 9, 30, tzinfo=dt.UTC)
    t_cet = dt.datetime(2026, 3, 1, 10, 0, tzinfo=cet)  # 09:00 UTC: before t_utc
    with db.session(eng) as s, s.begin():
        for t in (t_utc, t_cet):
            s.add(db.SessionRecord(patient_id="p1", started_at=t, settings={}, calibration={}, metrics={}))
    eng.dispose()
    eng = db.open_db(u)
    p = store.get_patient(eng, "p1")
    assert p.created_at.tzinfo is not None and p.created_at.utcoffset() == dt.timedelta(0)
    rows = store.patient_sessions(eng, "p1")
    assert [r.started_at for r in rows] == [t_cet, t_utc]
    assert all(r.started_at.utcoffset() == dt.timedelta(0) for r in rows)
    ((_p, n, last),) = store.list_patients(eng)
    assert n == 2 and last == t_utc and last.utcoffset() == dt.timedelta(0)
    with db.session(eng) as s, pytest.raises(Exception, match="timezone-aware"), s.begin():
        s.add(db.SessionRecord(patient_id="p1", started_at=dt.datetime(2026, 3, 2), settings={}, calibration={}))
    eng.dispose()
