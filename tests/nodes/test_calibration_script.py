"""The calibration script (nodes/assembly.py): the timed one as before, the adaptive one's hold,
"next" and timeout, fed synthetic centres of gravity (no devices)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.config import SessionConfig
from pacavatar.msgs import CenterOfGravity, Phase
from pacavatar.nodes.assembly import MIN_PHASE_SAMPLES, CalibrationScript
from pacavatar.perceive.steady import SteadyHoldConfig

ADAPTIVE = SessionConfig(calib_script="adaptive", calib_timeout_s=10.0)
LEANS = {Phase.FORWARD: (0.0, 0.05), Phase.BACK: (0.0, -0.04), Phase.LEFT: (-0.05, 0.0), Phase.RIGHT: (0.05, 0.0)}


def cog(t: float, x: float, y: float, valid: bool = True) -> CenterOfGravity:
    return CenterOfGravity(t_s=t, x_m=x, y_m=y, total_load=10.0 if valid else 0.0, valid=valid)


def run(script: CalibrationScript, posture, t_end: float, dt: float = 0.01, on_step=None) -> list[tuple[float, str]]:
    """Step the script at 100 Hz as a runner does: due steps, then the CoG of ``posture(phase, t)``."""
    began: list[tuple[float, str]] = []
    phase = None
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        for step in script.due(t):
            began.append((t, step.phase))
            phase = step.phase
            if on_step is not None:
                on_step(step, t)
        if phase is not None:
            c = posture(phase, t)
            if c is not None:
                script.observe(c)
    return began


def held_posture(phase: str, t: float) -> CenterOfGravity:
    x, y = LEANS.get(phase, (0.0, 0.0))
    return cog(t, x + 0.001 * math.sin(37 * t), y)


def test_the_timed_script_is_the_papers_and_may_skip_the_empty_phase() -> None:
    # the paper's script, each posture held once
    once = CalibrationScript.for_session(SessionConfig(duration_s=60.0, calib_lean_holds=1))
    assert [(st.t_s, st.phase) for st in once.steps] == [
        (0.0, "empty"), (1.0, "neutral"), (5.0, "forward"), (7.5, "back"), (10.0, "left"), (12.5, "right"),
        (15.0, "settle"), (16.0, "drive"),
    ]  # fmt: skip
    sc = SessionConfig(duration_s=60.0)  # the default: each lean held twice, neutral again between the rounds
    s = CalibrationScript.for_session(sc)
    assert not s.adaptive
    assert [(st.t_s, st.phase) for st in s.steps] == [
        (0.0, "empty"), (1.0, "neutral"), (5.0, "forward"), (7.5, "back"), (10.0, "left"), (12.5, "right"),
        (15.0, "neutral"), (19.0, "forward"), (21.5, "back"), (24.0, "left"), (26.5, "right"),
        (29.0, "settle"), (30.0, "drive"),
    ]  # fmt: skip
    assert s.steps[-1].duration_s == 30.0 and s.calibration_s == sc.calibration_s == 30.0
    skip = CalibrationScript.for_session(sc, t0_s=3.0, skip_empty=True)
    assert [st.phase for st in skip.steps][:2] == ["neutral", "forward"] and skip.steps[0].t_s == 3.0
    began = run(s, held_posture, 32.0)  # the CoGs are not what ends a timed phase
    assert [t for t, _ in began] == pytest.approx([st.t_s for st in s.steps])
    assert s.take_picked() == []  # the node picks a timed phase's samples itself


def test_a_steady_hold_ends_each_posture_phase_and_its_samples_calibrate() -> None:
    s = CalibrationScript.for_session(ADAPTIVE, end_s=math.inf, steady=SteadyHoldConfig(hold_s=1.0))
    began = run(s, held_posture, 20.0)
    phases = [p for _, p in began]
    rounds = ["neutral", "forward", "back", "left", "right"] * 2  # every posture held twice
    assert phases == ["empty", *rounds, "settle", "drive"]
    assert s.ended_by == [(p, "hold") for p in rounds]
    times = {p: t for t, p in began}  # the second hold of each
    assert began[1] == (pytest.approx(1.0), "neutral")  # the empty mattress stays timed
    for a, b in (("neutral", "forward"), ("forward", "back"), ("right", "settle")):
        assert 1.0 <= times[b] - times[a] < 1.2  # a hold of 1 s, not the 10 s timeout
    assert 1.0 <= times["neutral"] - began[5][0] < 1.2  # the first hold of right, then neutral again
    assert times["drive"] - times["settle"] == pytest.approx(1.0, abs=0.011)
    picked = dict(s.take_picked())
    assert set(picked) == {"neutral", "forward", "back", "left", "right"}
    assert np.allclose(picked["forward"].mean(axis=0), LEANS["forward"], atol=0.002)
    assert all(len(xy) >= 100 for xy in picked.values())  # the hold's samples at 100 Hz


def test_next_ends_a_posture_phase_at_once_but_not_before_it_has_samples() -> None:
    s = CalibrationScript.for_session(ADAPTIVE, end_s=math.inf, steady=SteadyHoldConfig(hold_s=30.0))
    run(s, held_posture, 0.2)
    assert s.request_next(0.2) is False  # 0.2 s of the empty mattress: too little to zero it
    s = CalibrationScript.for_session(ADAPTIVE, end_s=math.inf, steady=SteadyHoldConfig(hold_s=30.0))
    began: list[tuple[float, str]] = []
    presses: list[float] = []  # "next" half a second into each posture phase (the 30 s hold never comes)
    phase = None
    for k in range(1800):
        t = k * 0.01
        if presses and t >= presses[0] - 1e-9:
            assert s.request_next(t) is True
            presses.pop(0)
        for step in s.due(t):
            began.append((t, step.phase))
            phase = step.phase
            if phase in ("neutral", "forward", "back", "left", "right"):
                assert s.request_next(t) is False  # nothing of the posture seen yet
                presses.append(t + 0.5)
        if phase is not None:
            s.observe(held_posture(phase, t))
    times = {p: t for t, p in began}
    assert s.ended_by == [(p, "next") for p in ("neutral", "forward", "back", "left", "right")] * 2
    assert times["forward"] - times["neutral"] == pytest.approx(0.5, abs=0.011)
    assert times["drive"] == pytest.approx(1.0 + 10 * 0.5 + 1.0, abs=0.1)
    assert s.request_next(times["drive"] + 1) is False  # driving: nothing to end
    picked = dict(s.take_picked())
    assert all(len(xy) >= MIN_PHASE_SAMPLES for xy in picked.values())
    assert np.allclose(picked["left"].mean(axis=0), LEANS["left"], atol=0.002)


def test_a_timeout_ends_a_phase_never_held_and_repeats_one_with_nobody_seated() -> None:
    s = CalibrationScript.for_session(
        SessionConfig(calib_script="adaptive", calib_timeout_s=2.0), end_s=math.inf, steady=SteadyHoldConfig()
    )

    def restless(phase: str, t: float) -> CenterOfGravity | None:
        if phase == Phase.NEUTRAL and t < 3.0:
            return cog(t, 0.0, 0.0, valid=False)  # nobody on the mattress for the first neutral phase
        return cog(t, 0.03 * math.sin(2.0 * t), 0.03 * math.cos(2.0 * t))  # never still

    began = run(s, restless, 26.0)
    phases = [p for _, p in began]
    assert phases[:3] == ["empty", "neutral", "neutral"]  # the first neutral phase saw nobody: again
    assert s.ended_by[0] == ("neutral", "repeat") and s.ended_by[1] == ("neutral", "timeout")
    assert [h for _, h in s.ended_by[1:]] == ["timeout"] * 10
    times = [t for t, p in began if p == "drive"]
    assert times == [pytest.approx(1.0 + 2.0 + 10 * 2.0 + 1.0)]
    picked = dict(s.take_picked())
    # after a timeout the phase's last part calibrates, as in the timed script (settle_fraction 0.45)
    assert 100 <= len(picked["forward"]) <= 115


def test_next_on_the_timed_script_moves_the_later_steps_earlier_once_the_phase_is_sampled() -> None:
    s = CalibrationScript.for_session(SessionConfig(duration_s=60.0))
    assert s.request_next(0.0) is False  # nothing started yet
    s.due(0.0)
    assert s.request_next(0.2) is False  # the empty mattress, not yet 0.3 s of it
    assert s.request_next(0.5) is True and s.request_next(0.5) is False
    assert [st.phase for st in s.due(0.5)] == ["neutral"]
    # the node samples a timed posture from 45 % of its 4 s on (1.8 s): "next" needs 0.3 s of that
    assert s.request_next(0.5 + 2.0) is False
    assert s.request_next(0.5 + 2.2) is True
    assert s.steps[1].duration_s == pytest.approx(2.2)
    assert [st.t_s for st in s.steps] == pytest.approx(
        [0.0, 0.5, 2.7, 5.2, 7.7, 10.2, 12.7, 16.7, 19.2, 21.7, 24.2, 26.7, 27.7]
    )
    assert s.steps[-1].t_s + s.steps[-1].duration_s == pytest.approx(60.0)  # driving ends on time
    assert [st.phase for st in s.due(2.7)] == ["forward"]
    assert s.request_next(2.8) is False  # the forward phase has only just begun
    assert s.ended_by == [("empty", "next"), ("neutral", "next")]
    for k in range(30, 600):
        s.due(k / 10)
    assert s.request_next(30.0) is False  # driving: "next" means nothing
    assert sum(st.duration_s for st in s.steps) == pytest.approx(60.0)


@pytest.mark.slow  # two 31 s simulated sessions, ~10 s CPU
def test_the_adaptive_script_calibrates_the_simulated_patient_in_a_session_as_the_timed_one_does() -> None:
    from pacavatar.config import SystemConfig
    from pacavatar.nodes.session import Session

    cal = {}
    for kind in ("timed", "adaptive"):
        sc = SessionConfig(
            duration_s=31.0, seed=3, profile="essential_tremor", devices="sim", run_slam=False,
            run_cognition=False, record_camera=False, calib_script=kind,
        )  # fmt: skip
        s = Session(SystemConfig(session=sc))
        s.run()
        cal[kind] = s.operator.calibration
        if kind == "adaptive":
            assert [h for _, h in s.operator_side.script.ended_by] == ["hold"] * 10
            assert s.operator_side.script.steps[-1].t_s < 30.0  # sooner than the timed script's 30 s
    t, a = cal["timed"], cal["adaptive"]
    assert t is not None and a is not None
    for name in ("range_forward_m", "range_back_m", "range_left_m", "range_right_m"):
        assert getattr(a, name) == pytest.approx(getattr(t, name), rel=0.25), name
    assert abs(a.neutral_x_m - t.neutral_x_m) < 0.01 and abs(a.neutral_y_m - t.neutral_y_m) < 0.01


def test_the_adaptive_script_holds_each_posture_a_second_time_with_its_own_progress() -> None:
    """The second round: neutral again, then each lean again, each ended by its own steady hold;
    the progress bar starts from zero in every hold, "next" ends a second hold as it does a first,
    and the samples of both holds of a lean calibrate it."""
    s = CalibrationScript.for_session(ADAPTIVE, end_s=math.inf, steady=SteadyHoldConfig(hold_s=1.0))
    progress: dict[int, list[float]] = {}
    began: list[tuple[float, str]] = []

    def on_step(step, t):
        began.append((t, step.phase))

    phase = None
    pressed = False
    for k in range(2001):
        t = k * 0.01
        for step in s.due(t):
            on_step(step, t)
            phase = step.phase
        if phase is None:
            continue
        s.observe(held_posture(phase, t))
        p = s.hold_progress()
        if p is not None:
            progress.setdefault(len(began), []).append(p)
        n_forward = sum(1 for _, q in began if q == Phase.FORWARD)
        if n_forward == 2 and phase == Phase.FORWARD and not pressed and t - began[-1][0] >= 0.5:
            assert s.request_next(t) is True  # "next" ends the second forward hold early
            pressed = True
    phases = [p for _, p in began]
    assert phases == ["empty", *(["neutral", "forward", "back", "left", "right"] * 2), "settle", "drive"]
    hows = [h for _, h in s.ended_by]
    assert hows == ["hold"] * 6 + ["next"] + ["hold"] * 3
    second_neutral = phases.index("neutral", 2) + 1  # its number in ``began``
    for i in (3, second_neutral, second_neutral + 2):  # first forward, second neutral, second back
        ps = progress[i]
        assert ps[0] < 0.2 and max(ps) == 1.0 and all(0.0 <= v <= 1.0 for v in ps), (i, ps[:3])
    picked = s.take_picked()
    forward = [xy for ph, xy in picked if ph == Phase.FORWARD]
    assert len(forward) == 2 and all(np.allclose(xy.mean(axis=0), LEANS["forward"], atol=0.002) for xy in forward)
