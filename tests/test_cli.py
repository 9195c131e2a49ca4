import subprocess
import sys

import pytest

from pacavatar.cli import main


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--profile", "nobody"], "unknown profile 'nobody'"),
        (["--duration", "-5"], "duration_s"),
        (["--seed", "-1"], "seed"),
    ],
)
def test_demo_bad_input_exit_2_nothing_written(tmp_path, capsys, args, needle):
    out = tmp_path / "run"
    rc = main(["demo", "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_demo_bad_scenario_and_profile_files(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[room\n")
    out = tmp_path / "run"
    assert main(["demo", "--out", str(out), "--scenario", str(bad)]) == 2
    assert "bad.toml" in capsys.readouterr().err
    prof = tmp_path / "p.toml"
    prof.write_text('name = "p"\nreaction_delay_s = -1\n')
    assert main(["demo", "--out", str(out), "--profile", str(prof)]) == 2
    assert "reaction_delay_s" in capsys.readouterr().err
    assert not out.exists()


def test_demo_writes_recording_and_report(tmp_path, capsys):
    out = tmp_path / "run"
    short = tmp_path / "short.toml"  # the one-round calibration (16 s), then 4 s of driving
    short.write_text("[session]\ncalib_lean_holds = 1\n")
    rc = main(["demo", "--duration", "20", "--seed", "2", "--out", str(out), "--no-progress", "--config", str(short)])
    assert rc == 0
    text = capsys.readouterr().out
    assert str(out / "session.mcap") in text and str(out / "report.html") in text
    html = (out / "report.html").read_text()
    assert "Lateral deviation" in html and "data:image/png;base64," in html
    assert 'src="http' not in html  # self-contained: nothing fetched from the network
    assert (out / "config.toml").read_text().count("seed = 2") == 1
    assert not list(out.glob("*.part"))


def test_a_demo_that_ends_during_the_calibration_still_reports(tmp_path, capsys):
    """The default calibration (two rounds, 30 s) outlasts a 6 s demo: no driving, yet a whole report
    (warnings are errors here: a figure with nothing to plot must say so, not ask for an empty legend)."""
    out = tmp_path / "run"
    rc = main(["demo", "--duration", "6", "--devices", "sim", "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    html = (out / "report.html").read_text()
    assert "CoG spectrum" in html and "data:image/png;base64," in html


def test_profiles_command(capsys):
    assert main(["profiles"]) == 0
    assert "essential_tremor" in capsys.readouterr().out


def test_console_script_installed():
    r = subprocess.run([sys.executable, "-m", "pacavatar.cli", "profiles"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "healthy" in r.stdout
