import csv
import math

import pytest

from pacavatar.act.sensitivity import equivalent_lowpass_cutoff_hz
from pacavatar.experiment import main, summarise


@pytest.mark.slow
def test_experiment_runs_three_modes_with_an_equal_lag_baseline(tmp_path, capsys):
    out = tmp_path / "exp"
    rc = main(["--profiles", "essential_tremor", "--seeds", "1", "--duration", "36", "--jobs", "1", "--out", str(out), "--no-progress"])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert sorted(r["mode"] for r in rows) == ["lowpass", "off", "on"]
    on = next(r for r in rows if r["mode"] == "on")
    lp = next(r for r in rows if r["mode"] == "lowpass")
    off = next(r for r in rows if r["mode"] == "off")
    assert float(off["added_lag_ms"]) == 0.0
    assert float(on["added_lag_ms"]) > 0.0
    # the baseline's cutoff is the one whose lag equals the "on" mode's measured lag
    assert float(lp["lowpass_cutoff_hz"]) == pytest.approx(equivalent_lowpass_cutoff_hz(float(on["added_lag_ms"]) / 1000.0), rel=1e-6)
    assert float(lp["added_lag_ms"]) == pytest.approx(float(on["added_lag_ms"]), rel=0.15)
    text = (out / "summary.md").read_text()
    assert "essential_tremor" in text and "equal-lag low-pass" in text
    assert (out / "experiment.html").exists()


def test_unknown_profile_is_exit_2(tmp_path, capsys):
    assert main(["--profiles", "nobody", "--out", str(tmp_path / "x")]) == 2
    assert "nobody" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_summary_compares_against_off():
    rows = []
    for mode, rms in (("off", 4.0), ("on", 3.0), ("lowpass", 3.5)):
        rows.append({"profile": "p", "seed": 0, "mode": mode, "rms_cm": rms, "p95_cm": 1.0, "departures": 0, "completion_s": math.nan, "collisions": 0, "added_lag_ms": 1.0})
    table, verdicts = summarise(rows, ["p"])
    assert "-25.0 %" in table
    assert verdicts[0]["on_vs_off_pct"] == pytest.approx(-25.0)
    assert verdicts[0]["on_vs_lowpass_pct"] == pytest.approx(100 * (3.0 - 3.5) / 3.5)
