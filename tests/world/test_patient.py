import dataclasses

import numpy as np
import pytest

from pacavatar.perceive.line import LineObservation
from pacavatar.perceive.pressure import CogEstimator, MatCalibration
from pacavatar.record.metrics import cog_spectrum
from pacavatar.world.patient import Patient, ProfileError, load_profile, profile_names

PROFILES = ["healthy", "essential_tremor", "parkinsonian", "reduced_rom", "hemiparesis", "slow_reaction"]


def test_all_named_profiles_load():
    assert set(PROFILES) <= set(profile_names())
    for name in PROFILES:
        p = load_profile(name)
        assert p.name == name and p.description


def cog_trace(patient: Patient, seconds: float, rate_hz: float = 100.0):
    est = CogEstimator(MatCalibration(offsets=tuple(float(v) for v in patient._offset + 3.0)))
    ts = np.arange(1, int(seconds * rate_hz)) / rate_hz
    xy = np.array([est.raw_cog(patient.counts(t))[:2] for t in ts])
    return ts, xy


@pytest.mark.parametrize("name", ["essential_tremor", "parkinsonian"])
def test_tremor_is_visible_at_its_frequency(name):
    p = Patient(load_profile(name), seed=3)
    p.instruct("neutral")
    p.instruct("forward")  # holding a lean: an action tremor shows, a rest tremor too
    ts, xy = cog_trace(p, 30.0)
    f_tremor = p.params.tremor_freq_hz
    lo, hi = load_profile(name).tremor_freq_hz
    assert lo <= f_tremor <= hi
    # project on the tremor's direction
    th = p.params.tremor_direction_rad
    s = xy[:, 0] * np.cos(th) + xy[:, 1] * np.sin(th)
    f, psd = cog_spectrum(ts, s[200:] if len(s) > 400 else s, 100.0)
    band = (f > 2.5) & (f < 12)
    peak = f[band][np.argmax(psd[band])]
    assert abs(peak - f_tremor) < 0.5
    assert psd[band].max() > 30 * np.median(psd[band])


def test_healthy_has_no_tremor_peak():
    p = Patient(load_profile("healthy"), seed=3)
    p.instruct("neutral")
    ts, xy = cog_trace(p, 30.0)
    f, psd = cog_spectrum(ts, xy[200:, 0], 100.0)
    band = (f > 2.5) & (f < 12)
    assert psd[band].max() < 30 * np.median(psd[band])


def test_same_seed_same_person_and_pressure():
    a = Patient(load_profile("essential_tremor"), seed=11)
    b = Patient(load_profile("essential_tremor"), seed=11)
    c = Patient(load_profile("essential_tremor"), seed=12)
    assert a.params == b.params and a.params != c.params
    for p in (a, b, c):
        p.instruct("neutral")
    ca = [a.counts(t / 100) for t in range(1, 200)]
    cb = [b.counts(t / 100) for t in range(1, 200)]
    assert all((x == y).all() for x, y in zip(ca, cb))


def _trace(p: Patient, n: int = 200) -> np.ndarray:
    p.instruct("neutral")
    return np.array([p.counts(t / 100) for t in range(1, n)])


def test_repeat_0_is_the_seed_as_before_and_a_repeat_is_the_same_person_with_new_noise():
    prof = load_profile("essential_tremor")
    first = Patient(prof, seed=11)
    zero, again, third = (Patient(prof, seed=11, repeat=r) for r in (0, 1, 2))
    # who they are and their mattress: from the seed alone
    for p in (zero, again, third):
        assert p.params == first.params
        np.testing.assert_array_equal(p._offset, first._offset)
        np.testing.assert_array_equal(p._f_half, first._f_half)
    t_first, t_zero, t_again, t_third = (_trace(p) for p in (first, zero, again, third))
    np.testing.assert_array_equal(t_zero, t_first)  # repeat 0: byte for byte what the seed gave
    assert not np.array_equal(t_again, t_first) and not np.array_equal(t_third, t_again)
    # the new noise is the same kind of noise: the seated pressure stays that person's
    assert abs(float(t_again.mean()) - float(t_first.mean())) < 0.02 * float(t_first.mean())
    np.testing.assert_array_equal(_trace(Patient(prof, seed=11, repeat=1)), t_again)  # and it is seeded
    with pytest.raises(ValueError, match="repeat"):
        Patient(prof, seed=11, repeat=-1)


def test_empty_mattress_reads_offsets_only_and_seated_reads_weight():
    p = Patient(load_profile("healthy"), seed=0)
    empty = p.counts(0.1)
    assert empty.max() < 60
    p.instruct("neutral")
    seated = p.counts(1.0)
    assert seated.dtype == np.uint16 and seated.max() > 1000 and seated.max() <= 4095


def test_leaning_moves_the_centre_of_pressure_within_the_range():
    p = Patient(load_profile("reduced_rom"), seed=2)
    p.instruct("neutral")
    p.advance_to(2.0)
    x0, y0 = p.centre_of_pressure()
    p.instruct("forward")
    p.advance_to(5.0)
    x1, y1 = p.centre_of_pressure()
    assert y1 - y0 == pytest.approx(
        p.params.rom_forward_m * np.exp(-p.params.fatigue_rom_loss_per_min * 5 / 60), abs=0.01
    )
    p.instruct("left")
    p.advance_to(8.0)
    assert p.centre_of_pressure()[0] < x0 - 0.5 * p.params.rom_left_m


def test_hemiparesis_reaches_less_toward_the_weak_side():
    p = Patient(load_profile("hemiparesis"), seed=2)
    assert p.params.weak_side == "left"
    p.instruct("left")
    p.advance_to(4.0)
    left = -(p.centre_of_pressure()[0] - p.neutral[0])
    p.instruct("right")
    p.advance_to(8.0)
    right = p.centre_of_pressure()[0] - p.neutral[0]
    assert left < 0.7 * right


def test_reaction_delay_holds_back_the_decision():
    p = Patient(load_profile("slow_reaction"), seed=1)
    p.instruct("drive")
    pts = np.array([[0.3, 0.0], [0.5, 0.2], [0.7, 0.4]])
    p.see(LineObservation(t_s=0.0, visible=True, points_ground=pts, points_px=pts, lateral_m=0.0, heading_rad=0.5))
    p.advance_to(p.params.reaction_delay_s * 0.9)
    assert abs(p._intent).sum() == 0
    p.advance_to(p.params.reaction_delay_s + 0.01)
    assert p._intent[1] > 0 and p._intent[0] < 0  # forward, and turning left (line to the left)


@pytest.mark.parametrize(
    "text,field",
    [
        ('name = "x"\nreaction_delay_s = 9.0\n', "reaction_delay_s"),
        ('name = "x"\ntremor_freq_hz = [8.0, 4.0]\n', "tremor_freq_hz"),
        ('name = "x"\nweight_kg = "heavy"\n', "weight_kg"),
        ('name = "x"\nwobble = 1\n', "wobble"),
        ('name = "x"\ntremor_type = "loud"\n', "tremor_type"),
        ("reaction_delay_s = 0.3\n", "name"),
        ('name = "x"\nrom_left_m = [0.1]\n', "rom_left_m"),
        ("name = [\n", "TOML"),
    ],
)
def test_bad_profiles_name_the_field(tmp_path, text, field):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ProfileError, match=field):
        load_profile(f)


def test_custom_profile_file(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('name = "mine"\ntremor_freq_hz = 5.0\ntremor_amp_m = 0.01\ntremor_type = "rest"\n')
    p = load_profile(f)
    assert p.tremor_freq_hz == (5.0, 5.0)


def test_unknown_profile_name():
    with pytest.raises(ProfileError, match="unknown profile 'nobody'"):
        load_profile("nobody")


def plain_counts(p: Patient, noise: np.ndarray) -> np.ndarray:
    """The seat model as the plain numpy formula (what ``counts`` computed before its kernels)."""
    ph = p.physics
    cx, cy = p.centre_of_pressure()
    dx = p._pos[:, 0] - cx
    dy = p._pos[:, 1] - cy
    s, hs = ph.ischial_sigma_m, ph.ischial_half_spacing_m
    k_i = -1.0 / (2 * s * s)
    dy2 = dy * dy
    isch = (np.exp(k_i * ((dx - hs) ** 2 + dy2)) + np.exp(k_i * ((dx + hs) ** 2 + dy2))) / (2 * np.pi * s * s)
    sx, sy = ph.thigh_sigma_x_m, ph.thigh_sigma_y_m
    ty = dy - ph.thigh_offset_m
    thigh = np.exp(-(dx * dx) / (2 * sx * sx) - (ty * ty) / (2 * sy * sy)) / (2 * np.pi * sx * sy)
    force = p._force_scale * ((1 - ph.thigh_weight) * 0.5 * isch + ph.thigh_weight * thigh)
    c = 4095.0 * force / (force + p._f_half) + p._offset + noise
    return np.clip(np.rint(c), 0, 4095).astype(np.uint16)


@pytest.mark.parametrize("name", ["essential_tremor", "hemiparesis", "healthy"])
def test_counts_are_bit_for_bit_the_plain_seat_formula(name):
    """The numba kernels around np.exp compute exactly what the numpy formula does, step by step,
    through leans, sway and tremor (a speed-up that changed a bit would change every seed)."""
    p = Patient(load_profile(name), seed=11)
    twin = Patient(load_profile(name), seed=11)  # draws the same noise, for the reference
    for k, phase in enumerate(["empty", "neutral", "forward", "left", "right", "back"]):
        p.instruct(phase)
        twin.instruct(phase)
        for i in range(150):
            t = (k * 150 + i + 1) * 0.01
            got = p.counts(t)
            twin.advance_to(t)
            noise = twin.rng.normal(0.0, twin.physics.adc_noise_counts, 16)
            if phase == "empty":
                want = np.clip(np.rint(twin._offset + noise), 0, 4095).astype(np.uint16)
            else:
                want = plain_counts(twin, noise)
            assert got.dtype == np.uint16 and np.array_equal(got, want), (phase, i)
    # a replaced physics (clinic/validate does so) is taken up
    p.physics = dataclasses.replace(p.physics, thigh_weight=0.5, adc_noise_counts=0.0)
    twin.physics = p.physics
    got = p.counts(p.t_s + 0.01)
    twin.advance_to(p.t_s)
    assert np.array_equal(got, plain_counts(twin, twin.rng.normal(0.0, 0.0, 16)))
