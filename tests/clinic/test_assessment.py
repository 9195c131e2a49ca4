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
@pytest.mark.parametrize(
    "name", ["healthy_fixed", "essential_tremor_fixed", "slow_reaction_fixed", "hemiparesis_fixed", "reduced_rom_fixed"]
)
def test_simulated_patients_with_fixed_parameters(name):
    path = next(p for p in validate.profiles() if p.stem == name)
    res = validate.run_one(str(path), 0, 60.0)  # 30 s of calibration, 30 s of driving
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


KEYS = ("rom_forward_m", "rom_back_m", "rom_left_m", "rom_right_m")


def _rom_errors(est, rom) -> np.ndarray:
    return np.array([est[k].value / true - 1 for k, true in zip(KEYS, rom)])


def test_a_lateral_lean_does_not_count_as_neutral_forward_and_back(make_session, monkeypatch):
    """The mattress is not separable: a full lateral lean moves the measured y too (here by 3 mm).
    The neutral reference comes from the stretches at neutral on both axes only; counting the
    lateral leans as neutral on y (as before) biased the forward range low and the backward high."""
    rom = (0.06, 0.04, 0.05, 0.05)
    data = make_session(seed=2, drive_s=5.0, rom=rom, holds=2, crosstalk_y_m=0.003, sway_m=0.0)
    err = _rom_errors(assessment.assess(data), rom)
    assert np.abs(err).max() < 0.01, err
    monkeypatch.setattr(assessment, "STRICT_NEUTRAL", False)
    old = _rom_errors(assessment.assess(data), rom)
    assert old[0] < -0.015 and old[1] > 0.02, old  # forward low, back high by about 1.5 mm


def test_the_neutral_reference_waits_for_a_slow_return(make_session):
    """The way back to neutral from the right is slow (0.8 s: toward a weak left side); the
    neutral stretch after it starts when the return, fitted on its own, is over, so its tail does
    not shift the reference right (and the left range up)."""
    rom = (0.06, 0.04, 0.03, 0.06)
    data = make_session(seed=3, drive_s=5.0, rom=rom, holds=2, return_tau_s=0.8, sway_m=0.0)
    err = _rom_errors(assessment.assess(data), rom)
    assert np.abs(err).max() < 0.015, err


@pytest.mark.slow  # 2 x 24 synthetic sessions assessed, ~10 s of CPU
def test_two_holds_of_each_lean_halve_the_sways_share_and_the_ci_covers_the_truth(make_session):
    """A slow postural sway (Ornstein-Uhlenbeck, 4 mm RMS, 1.5 s) offsets each hold of a lean by
    about its RMS. Averaging two holds (and two neutral holds) brings the ranges closer to the truth
    than the first round alone, and the 95 % CI, which adds the sway's share, covers the truth."""
    rom = (0.045, 0.032, 0.035, 0.04)
    two, one, covered = [], [], []
    for seed in range(24):
        data = make_session(seed=seed, drive_s=5.0, rom=rom, holds=2, sway_m=0.0005, sway_ou_m=0.004)
        est = assessment.assess(data, seed=seed)
        two.append(_rom_errors(est, rom))
        covered += [est[k].ci95[0] <= true <= est[k].ci95[1] for k, true in zip(KEYS, rom)]
        # the first round alone: its settling second, then driving (where the second round was)
        first = [*data.phases[:6], (data.phases[6][0] + 1.0, "drive", 5.0)]
        est1 = assessment.assess(assessment.SessionData(cog=data.cog, phases=first), seed=seed)
        one.append(_rom_errors(est1, rom))
    rms2, rms1 = np.sqrt(np.mean(np.square(two))), np.sqrt(np.mean(np.square(one)))
    assert rms2 < 0.85 * rms1, (rms2, rms1)
    assert np.mean(covered) >= 0.85, np.mean(covered)


def test_a_slow_lean_is_fitted_until_the_operator_reacts_to_the_next_cue(make_session, monkeypatch):
    """A slow side (time constant 0.75 s, reaction 0.36 s) is still approaching its lean when the
    2.5-s phase ends (2.9 time constants in): the operator keeps leaning until they react to the
    next cue, and the fit window runs that far, so the approach is seen to its end. Cut at the
    phase's end, the fit read the position there, about 5 % short of the lean."""
    rom = (0.06, 0.045, 0.03, 0.06)
    data = make_session(seed=5, drive_s=5.0, rom=rom, holds=2, reaction_s=0.36, tau_s=0.75, sway_m=0.0003)
    err = _rom_errors(assessment.assess(data), rom)
    assert np.abs(err).max() < 0.02, err
    monkeypatch.setattr(assessment, "REACTION_MARGIN_S", 99.0)  # no window past the phase's end
    old = _rom_errors(assessment.assess(data), rom)
    assert old.mean() < -0.03, old
