"""The dwell-target state machine (ui/dwell.py): lock-on, dwell, reset, refractory, gaze loss, look-away."""

import math

import numpy as np
import pytest

from pacavatar.ui.dwell import LOOK_AWAY, DwellConfig, DwellMachine, DwellTarget, Rect, display_to_camera

A = DwellTarget("arm", Rect(0.0, 0.8, 0.2, 0.2), "ARM")
S = DwellTarget("stop", Rect(0.8, 0.8, 0.2, 0.2), "STOP")
B = DwellTarget("next", Rect(0.2, 0.8, 0.2, 0.2), "NEXT")  # touches ARM's right edge
F = DwellTarget("floor", Rect(0.0, 0.4, 1.0, 0.4), point=True)
CENTRE = {"arm": (0.1, 0.9), "stop": (0.9, 0.9), "next": (0.3, 0.9)}
DT = 1 / 90  # a 90 Hz tracker


def run(m: DwellMachine, t0: float, t1: float, x: float, y: float, valid: bool = True) -> list:
    """Samples at 90 Hz from t0 (inclusive) to t1 (exclusive); the activations."""
    out = []
    for k in range(int(round((t1 - t0) / DT))):
        out += m.step(t0 + k * DT, x, y, valid)
    return out


def machine(**kw) -> DwellMachine:
    return DwellMachine((A, S, B, F), DwellConfig(**kw))


def test_lock_on_then_dwell_then_one_activation():
    m = machine()
    assert run(m, 0.0, 0.24, *CENTRE["arm"]) == []
    assert m.locked() is None and m.fill("arm") == 0.0  # still locking on
    assert run(m, 0.24, 0.75, *CENTRE["arm"]) == []
    assert m.locked() == "arm"
    assert m.fill("arm") == pytest.approx(0.5, abs=0.02)  # half of the 1 s dwell after 250 ms lock-on
    acts = run(m, 0.75, 1.4, *CENTRE["arm"])
    assert [a.name for a in acts] == ["arm"]
    assert acts[0].t_s == pytest.approx(1.25, abs=DT)
    assert acts[0].x == pytest.approx(0.1) and acts[0].y == pytest.approx(0.9)
    # staring on does not activate again: the target must be left first
    assert run(m, 1.4, 5.0, *CENTRE["arm"]) == []
    assert m.fill("arm") == 0.0


def test_stop_has_its_shorter_dwell():
    m = machine()
    acts = run(m, 0.0, 1.2, *CENTRE["stop"])
    assert [a.name for a in acts] == ["stop"]
    assert acts[0].t_s == pytest.approx(0.95, abs=DT)  # 250 ms lock-on + 700 ms


def test_leaving_resets_the_dwell():
    m = machine()
    run(m, 0.0, 1.0, *CENTRE["arm"])  # 80 % of the dwell
    assert m.fill("arm") > 0.7
    run(m, 1.0, 1.05, 0.5, 0.2)  # a glance away (inside the display, on no target)
    assert m.fill("arm") == 0.0 and m.locked() is None
    acts = run(m, 1.05, 2.2, *CENTRE["arm"])  # back: lock-on and the whole dwell again
    assert acts == []
    acts = run(m, 2.2, 2.5, *CENTRE["arm"])
    assert [a.name for a in acts] == ["arm"] and acts[0].t_s == pytest.approx(2.3, abs=DT)


def test_refractory_blocks_every_target_after_an_activation():
    m = machine(refractory_ms=1000.0)
    acts = run(m, 0.0, 1.0, *CENTRE["stop"])
    assert [a.name for a in acts] == ["stop"]
    t_stop = acts[0].t_s
    # straight to ARM: its lock-on and dwell count only from the end of the refractory time
    acts = run(m, 1.0, 3.7, *CENTRE["arm"])
    assert [a.name for a in acts] == ["arm"]
    assert acts[0].t_s == pytest.approx(t_stop + 1.0 + 1.25, abs=DT)
    assert m.snapshot()["refractory"] is True


def test_gaze_loss_after_150_ms_resets_and_never_activates():
    m = machine()
    run(m, 0.0, 1.0, *CENTRE["arm"])
    # a 100 ms blink: not lost, the dwell goes on
    run(m, 1.0, 1.1, math.nan, math.nan, valid=False)
    assert not m.gaze_lost and m.locked() == "arm"
    acts = run(m, 1.1, 1.4, *CENTRE["arm"])
    assert [a.name for a in acts] == ["arm"]
    # leave, come back, then lose the gaze for 200 ms in the middle of a dwell
    run(m, 1.4, 1.5, 0.5, 0.2)
    run(m, 3.0, 3.9, *CENTRE["arm"])
    assert m.fill("arm") > 0.5
    acts = run(m, 3.9, 4.1, math.nan, math.nan, valid=False)
    assert acts == [] and m.gaze_lost
    assert m.snapshot()["gaze_lost"] is True and m.fill("arm") == 0.0
    # invalid samples on and on: nothing, ever
    assert run(m, 4.1, 20.0, 0.1, 0.9, valid=False) == []
    # samples that stop coming count as lost too (the clock alone moves)
    m2 = machine()
    run(m2, 0.0, 0.9, *CENTRE["arm"])
    assert m2.step(1.06) == [] and m2.gaze_lost and m2.fill("arm") == 0.0
    assert m2.step(5.0) == []


def test_look_away_while_driving_asks_for_one_stop():
    m = machine(look_away_stop_ms=2000.0)
    m.set_driving(True, 0.0)
    run(m, 0.0, 1.0, 0.5, 0.2)  # watching the camera view
    assert run(m, 1.0, 2.9, 0.5, 1.4) == []  # below the display (valid samples off it) for 1.9 s
    acts = run(m, 2.9, 3.5, 0.5, 1.4)
    assert [a.name for a in acts] == [LOOK_AWAY]
    assert acts[0].t_s == pytest.approx(3.0, abs=DT)
    assert run(m, 3.5, 8.0, 0.5, 1.4) == []  # one stop per look-away
    run(m, 8.0, 8.5, 0.5, 0.2)  # back on the display
    acts = m.step(12.0)  # then the tracker sends nothing (lost) for 3.5 s
    assert [a.name for a in acts] == [LOOK_AWAY]
    # not driving: looking away does nothing
    m2 = machine()
    assert run(m2, 0.0, 5.0, 0.5, 1.4) == [] and m2.step(20.0) == []
    # no eye tracker at all (no sample ever): driving is never stopped for it
    m3 = machine()
    m3.set_driving(True, 0.0)
    assert m3.step(1.0) == [] and m3.step(60.0) == []


def test_jitter_across_a_boundary_never_activates():
    # tracker noise centred on the border between ARM and NEXT: neither stays under the gaze
    rng = np.random.default_rng(1)
    m = machine()
    acts = []
    for k in range(90 * 60):  # a minute
        x = 0.2 + 0.01 * rng.standard_normal()
        acts += m.step(k * DT, x, 0.9)
    assert acts == []
    # small noise well inside a target does activate (it is a real dwell)
    m = machine()
    acts = []
    for k in range(200):
        acts += m.step(k * DT, 0.1 + 0.01 * rng.standard_normal(), 0.9 + 0.01 * rng.standard_normal())
    assert [a.name for a in acts] == ["arm"]


def test_saccades_passing_over_targets_do_not_activate():
    # fixations of 200-400 ms hopping between targets and the view: never 1.25 s on one target
    rng = np.random.default_rng(2)
    m = machine()
    t, acts = 0.0, []
    spots = [CENTRE["arm"], CENTRE["stop"], CENTRE["next"], (0.5, 0.2)]
    for _ in range(400):
        x, y = spots[int(rng.integers(len(spots)))] if rng.random() < 0.5 else (0.5, 0.2)
        dur = rng.uniform(0.2, 0.4)
        acts += [a for a in run(m, t, t + dur, x, y) if a.name != "stop"]
        t += dur
        acts += run(m, t, t + 0.03, 0.5, 0.2)  # the saccade back through the view
        t += 0.03
    assert acts == []


def test_point_target_needs_a_steady_fixation_and_reports_its_mean():
    m = machine()
    # wandering over the floor (steps larger than the radius) never activates
    acts = []
    for k in range(300):
        acts += m.step(k * DT, 0.2 + 0.002 * k, 0.6)
    assert acts == []
    acts = run(m, 10.0, 11.5, 0.42, 0.55)
    assert [a.name for a in acts] == ["floor"]
    assert (acts[0].x, acts[0].y) == pytest.approx((0.42, 0.55))
    # a disabled target never dwells
    m.set_enabled("floor", False)
    assert run(m, 12.0, 15.0, 0.6, 0.6) == [] and m.fill("floor") == 0.0


def test_config_is_validated_with_the_field_named():
    with pytest.raises(ValueError, match="dwell_ms"):
        DwellConfig(dwell_ms=300.0)
    with pytest.raises(ValueError, match="dwell_ms"):
        DwellConfig(dwell_ms=1600.0)
    with pytest.raises(ValueError, match="stop_dwell_ms"):
        DwellConfig(stop_dwell_ms=100.0)
    with pytest.raises(ValueError, match="lock_on_ms"):
        DwellConfig(lock_on_ms=-1.0)
    with pytest.raises(ValueError, match="look_away_stop_ms"):
        DwellConfig(look_away_stop_ms=100.0)
    DwellConfig(look_away_stop_ms=math.inf)  # never
    with pytest.raises(ValueError, match="unique"):
        DwellMachine((A, A))
    with pytest.raises(ValueError, match="width"):
        Rect(0.0, 0.0, 0.0, 0.1)


def test_display_to_camera():
    cam = Rect(0.1, 0.2, 0.5, 0.4)
    assert display_to_camera(0.1, 0.2, cam) == (0.0, 0.0)
    assert display_to_camera(0.35, 0.4, cam) == pytest.approx((0.5, 0.5))
    assert display_to_camera(0.6, 0.6, cam) == pytest.approx((1.0, 1.0))
    assert display_to_camera(0.05, 0.4, cam) is None
    assert display_to_camera(0.3, 0.7, cam) is None
    assert display_to_camera(math.nan, 0.4, cam) is None


def test_a_blink_while_staring_does_not_activate_the_same_target_again():
    m = machine()
    assert [a.name for a in run(m, 0.0, 1.4, *CENTRE["arm"])] == ["arm"]
    run(m, 1.4, 1.65, math.nan, math.nan, valid=False)  # a 250 ms blink: lost
    assert run(m, 1.65, 6.0, *CENTRE["arm"]) == []  # still the same look: no second ARM
    run(m, 6.0, 6.2, 0.5, 0.2)  # away and back: a new, deliberate dwell
    assert [a.name for a in run(m, 6.2, 7.6, *CENTRE["arm"])] == ["arm"]
