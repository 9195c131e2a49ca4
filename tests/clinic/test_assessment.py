"""The estimators on synthetic traces with known truth (fast), and on simulated patients with fixed
parameters (slow): ``clinic/validate.py`` is the full table."""

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.clinic import assessment, validate


def test_no_tremor_on_a_falling_voluntary_spectrum(make_session):
    # The old report named the lower band edge of a falling spectrum a "peak": here it must not be one.
    est = assessment.assess(make_session(seed=1))
    assert est["tremor_hz"].value is None and est["tremor_amplitude_m"].value is None
    assert est["tremor_hz"].note.startswith("no tremor")
    tr = make_session(seed=1).tremor()
    assert tr is not None and not tr.present and tr.ratio < tr.threshold


@pytest.mark.parametrize("f_hz,amp_m", [(4.5, 0.004), (6.0, 0.008), (9.0, 0.003)])
def test_tremor_frequency_and_amplitude(make_session, f_hz, amp_m):
    est = assessment.assess(make_session(seed=2, tremor_hz=f_hz, tremor_amp_m=amp_m))
    f, a = est["tremor_hz"], est["tremor_amplitude_m"]
    assert f.value is not None, f.note
    assert abs(f.value - f_hz) < 0.25
    assert abs(a.value - amp_m) / amp_m < 0.2
    assert f.ci95[0] <= f.value <= f.ci95[1] and a.ci95[0] < a.ci95[1]
    assert abs(math.hypot(est["tremor_amplitude_x_m"].value, est["tremor_amplitude_y_m"].value) - a.value) < 1e-6 * 10


def test_a_weak_tremor_below_the_test_is_not_reported(make_session):
    # 0.2 mm at 6 Hz is far below the voluntary spectrum's power there.
    assert assessment.assess(make_session(seed=3, tremor_hz=6.0, tremor_amp_m=0.0002))["tremor_hz"].value is None


def test_reaction_time_and_range_of_motion_from_the_cued_leans(make_session):
    rom = (0.09, 0.06, 0.08, 0.045)
    est = assessment.assess(make_session(seed=4, reaction_s=0.42, tau_s=0.3, rom=rom))
    rt = est["reaction_time_s"]
    assert abs(rt.value - 0.42) < 0.03 and rt.ci95[0] <= rt.value <= rt.ci95[1]
    for key, true in zip(("rom_forward_m", "rom_back_m", "rom_left_m", "rom_right_m"), rom):
        assert abs(est[key].value - true) / true < 0.05, key
        assert est[key].unit == "m"
    assert abs(est["movement_time_constant_s"].value - 0.3) < 0.08


def test_estimates_have_the_json_shape(make_session):
    est = assessment.assess(make_session(seed=5, drive_s=30))
    for k in assessment.ESTIMATE_KEYS:
        d = est[k].as_dict()
        assert set(d) >= {"value", "ci95", "unit"} and len(d["ci95"]) == 2


def test_too_short_a_session_says_so():
    data = assessment.SessionData(cog=np.zeros((0, 6)), phases=[])
    est = assessment.assess(data)
    assert all(est[k].value is None for k in assessment.ESTIMATE_KEYS)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["healthy_fixed", "essential_tremor_fixed", "slow_reaction_fixed"])
def test_simulated_patients_with_fixed_parameters(name):
    path = next(p for p in validate.profiles() if p.stem == name)
    res = validate.run_one(str(path), 0, 45.0)
    rows = validate.check(res)
    failed = [r for r in rows if not r[4]]
    assert not failed, failed
    if name == "healthy_fixed":
        assert res["estimates"]["tremor_hz"]["value"] is None


def test_the_validation_profiles_are_fixed_values():
    from pacavatar.world.patient import load_profile

    profs = validate.profiles()
    assert len(profs) >= 5
    for p in profs:
        prof = load_profile(str(p))
        for k, v in prof.to_dict().items():
            if isinstance(v, list):
                assert v[0] == v[1], f"{Path(p).name}: {k} is a range"


@pytest.mark.slow  # 40 synthetic sessions assessed, ~10 s of CPU
def test_range_of_motion_reference_averages_the_slow_sway_over_every_neutral_stretch(monkeypatch):
    """A slow postural sway (Ornstein-Uhlenbeck, 4 mm RMS, 1.5 s) offsets a reference taken from the
    neutral phase alone by about its RMS; the reference over every stretch the cues hold an axis at
    neutral carries less, so the ranges of motion come closer to the truth. Without sway both agree."""
    from tests.clinic.conftest import synthetic_session

    rom = (0.045, 0.032, 0.03, 0.04)
    keys = ("rom_forward_m", "rom_back_m", "rom_left_m", "rom_right_m")

    def errors(sway_m: float) -> np.ndarray:
        out = []
        for seed in range(10):
            data = synthetic_session(seed=seed, drive_s=5.0, rom=rom, sway_m=0.0)
            rng = np.random.default_rng(100 + seed)
            a = np.exp(-0.01 / 1.5)
            sway = np.zeros((len(data.cog), 2))
            for i in range(1, len(sway)):
                sway[i] = a * sway[i - 1] + sway_m * np.sqrt(1 - a * a) * rng.standard_normal(2)
            data.cog[:, 1:3] += sway
            est = assessment.assess(data, seed=seed)
            out += [est[k].value / true - 1 for k, true in zip(keys, rom)]
        return np.asarray(out)

    new, still = errors(0.004), errors(0.0)
    with monkeypatch.context() as m:  # the neutral phase alone, as before
        m.setattr(assessment, "_neutral_reference", lambda data, fits, axis: None)
        old, still_old = errors(0.004), errors(0.0)
    assert np.abs(still).max() < 0.01 and np.abs(still_old).max() < 0.01
    rms_new, rms_old = np.sqrt(np.mean(new**2)), np.sqrt(np.mean(old**2))
    assert rms_new < 0.95 * rms_old, (rms_new, rms_old)
