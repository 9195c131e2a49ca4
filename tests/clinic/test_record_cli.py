"""``demo --patient ID --db URL`` and ``watch --patient ID`` record the session; a database that
cannot be used stops them before anything runs or is written."""

import pytest

from pacavatar import cli
from pacavatar.clinic import db, store


def test_demo_with_a_damaged_database_runs_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"x" * 4096)
    out = tmp_path / "run"
    rc = cli.main(
        ["demo", "--patient", "p1", "--db", f"sqlite:///{bad}", "--duration", "5", "--out", str(out), "--no-progress"]
    )
    assert rc == 2 and not out.exists() and bad.read_bytes() == b"x" * 4096
    assert capsys.readouterr().err.count("\n") == 1
    assert cli.main(["demo", "--patient", "not ok!", "--db", f"sqlite:///{tmp_path / 'c.db'}", "--out", str(out)]) == 2
    assert not out.exists()


def test_watch_with_a_damaged_database_serves_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"x" * 4096)
    rc = cli.main(["watch", "--patient", "w1", "--db", f"sqlite:///{bad}", "--port", "0", "--exit-at-end"])
    cap = capsys.readouterr()
    assert rc == 2 and bad.read_bytes() == b"x" * 4096 and "display:" not in cap.out
    assert cap.err.startswith("pacavatar watch: error:") and cap.err.count("\n") == 1


@pytest.mark.slow
def test_demo_records_the_session_for_the_patient(tmp_path, capsys):
    u = f"sqlite:///{tmp_path / 'c.db'}"
    out = tmp_path / "run"
    rc = cli.main(
        [
            "demo",
            "--patient",
            "p9",
            "--db",
            u,
            "--duration",
            "42",  # 30 s of calibration (each lean held twice), then 12 s of driving as before
            "--devices",
            "sim",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    assert "patient:   p9, session 1" in capsys.readouterr().out
    eng = db.open_db(u)
    (r,) = store.patient_sessions(eng, "p9")
    assert r.recording_path == str((out / "session.mcap").resolve()) and r.report_path.endswith("report.html")
    assert r.source == "demo" and r.duration_s == 42 and r.settings["session"]["devices"] == "sim"
    assert r.calibration["range_forward_m"] > 0 and "rms_m" in r.metrics
    assert r.estimates["rom_forward_m"]["value"] > 0 and r.estimates["reaction_time_s"]["unit"] == "s"
    assert r.estimates["tremor_hz"]["value"] is None  # healthy
    rep = (out / "report.html").read_text(encoding="utf-8")
    assert "no tremor (largest peak" in rep and "band median" not in rep
    # the same estimates from the recording alone (what operator/experiment sessions can use)
    from pacavatar.clinic.assessment import SessionData, assess

    again = assess(SessionData.from_mcap(out / "session.mcap"), seed=0)
    assert again["rom_forward_m"].value == pytest.approx(r.estimates["rom_forward_m"]["value"], rel=1e-4)
    # the hook the live programs use: a recording and its config, nothing in memory
    sid = store.record_session(u, "op1", mcap_path=out / "session.mcap", config=r.settings, source="operator")
    (o,) = store.patient_sessions(eng, "op1")
    assert o.id == sid and o.source == "operator" and o.calibration == r.calibration
    assert o.estimates["reaction_time_s"]["value"] == pytest.approx(r.estimates["reaction_time_s"]["value"], rel=1e-4)
    eng.dispose()


@pytest.mark.slow
def test_watch_records_the_session(tmp_path, capsys):
    u = f"sqlite:///{tmp_path / 'c.db'}"
    rc = cli.main(
        [
            "watch",
            "--duration",
            "24",
            "--speed",
            "50",
            "--port",
            "0",
            "--exit-at-end",
            "--patient",
            "w1",
            "--db",
            u,
            "--config",
            str(_sim_config(tmp_path)),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    eng = db.open_db(u)
    (r,) = store.patient_sessions(eng, "w1")
    assert r.source == "watch" and r.estimates["rom_left_m"]["value"] > 0
    eng.dispose()


def _sim_config(tmp_path):
    p = tmp_path / "sim.toml"
    # one round of leans (16 s): the short sessions below still drive
    p.write_text('[session]\ndevices = "sim"\nrun_cognition = false\ncalib_lean_holds = 1\n')
    return p


# -- operator and experiment (the clinic's hook, cli.py) ---------------------------------------------
def test_operator_and_experiment_check_the_patient_before_anything_runs(tmp_path, capsys):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"x" * 4096)
    rec = tmp_path / "op.mcap"
    damaged = ["--patient", "p1", "--db", f"sqlite:///{bad}"]
    assert cli.main(["operator", "--http", "", "--record", str(rec), *damaged]) == 2
    assert cli.main(["operator", "--http", "", "--patient", "p1", "--db", f"sqlite:///{tmp_path / 'c.db'}"]) == 2
    out = tmp_path / "exp"
    assert cli.main(["experiment", "--profiles", "healthy", "--modes", "off", "--out", str(out), *damaged]) == 2
    assert cli.main(["experiment", "--profiles", "healthy", "--out", str(out), "--patient", "not ok!"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4 and all(line.startswith("pacavatar") for line in err)
    assert "--patient needs --record" in err[1] and "not ok!" in err[3]
    assert bad.read_bytes() == b"x" * 4096 and not rec.exists() and not out.exists()
    assert not (tmp_path / "c.db").exists()


def test_phase_cues_of_a_live_recording_count_once_and_an_open_phase_has_no_duration():
    from pacavatar.msgs import Event
    from pacavatar.record.tremor import phases_from_events

    ev = [Event(t_s=1.0, kind="operator.phase", detail="neutral", data={"duration_s": 4.0})] * 2
    ev += [Event(t_s=5.0, kind="operator.phase", detail="drive", data={"duration_s": None})] * 2
    (n, d) = phases_from_events(ev)
    assert n == (1.0, "neutral", 4.0) and d[:2] == (5.0, "drive") and d[2] != d[2]  # NaN


@pytest.mark.slow
def test_operator_records_its_session_for_the_patient(tmp_path, capsys):
    u = f"sqlite:///{tmp_path / 'c.db'}"
    rec = tmp_path / "op.mcap"
    short = tmp_path / "short.toml"  # each lean held once: the adaptive calibration ends well within 18 s
    short.write_text("[operator.session]\ncalib_lean_holds = 1\n")
    args = [
        "operator",
        "--duration",
        "18",
        "--http",
        "",
        "--no-cognition",
        "--record",
        str(rec),
        "--config",
        str(short),
    ]
    assert cli.main([*args, "--patient", "op1", "--db", u]) == 0, capsys.readouterr().err
    assert "patient:   op1, session 1" in capsys.readouterr().out
    eng = db.open_db(u)
    (r,) = store.patient_sessions(eng, "op1")
    assert r.source == "operator" and r.recording_path == str(rec.resolve()) and 17 < r.duration_s < 40
    assert r.calibration["range_forward_m"] > 0  # the operator.calibrated event of the recording
    rom = r.estimates["rom_forward_m"]["value"]
    assert rom == pytest.approx(r.calibration["range_forward_m"], rel=0.15)
    assert 0.1 < r.estimates["reaction_time_s"]["value"] < 0.6
    eng.dispose()


@pytest.mark.slow
def test_experiment_records_every_session_one_patient_per_profile(tmp_path, capsys):
    u = f"sqlite:///{tmp_path / 'c.db'}"
    rc = cli.main(
        [
            "experiment",
            "--profiles",
            "healthy",
            "--seeds",
            "1",
            "--modes",
            "off",
            "--sessions",
            "2",
            "--duration",
            "20",
            "--jobs",
            "1",
            "--out",
            str(tmp_path / "exp"),
            "--no-progress",
            "--patient",
            "ex",
            "--db",
            u,
        ]
    )
    assert rc == 0, capsys.readouterr().err
    eng = db.open_db(u)
    rows = store.patient_sessions(eng, "ex-healthy")
    assert [r.source for r in rows] == ["experiment", "experiment"]
    assert all(r.profile == "healthy" and r.duration_s == 20 for r in rows)
    assert all(r.estimates["rom_forward_m"]["value"] > 0 for r in rows)
    eng.dispose()


def test_the_model_folder_is_recorded_with_the_session(tmp_path):
    """The issue's "the paths of its recording, report and model folder": the hook stores the
    program's --model folder (the operator's dest is model_dir), resolved."""
    import argparse
    import types

    from pacavatar.clinic.hooks import PatientRecording

    u = f"sqlite:///{tmp_path / 'c.db'}"
    args = argparse.Namespace(patient="m1", db=u, model_dir=str(tmp_path / "models" / "m1"))
    result = types.SimpleNamespace(metrics=None, mcap_path=None, config={"session": {"seed": 3}}, wall_s=1.0)
    assert "patient:   m1, session 1" in PatientRecording("watch").finished(args, result)
    eng = db.open_db(u)
    (r,) = store.patient_sessions(eng, "m1")
    assert r.model_dir == str((tmp_path / "models" / "m1").resolve()) and r.source == "watch" and r.seed == 3
    eng.dispose()
