"""The rest/drive clutch of the operator node and NEXT on the calibration script (the display's
dwell targets act through them, ui/dwell.py)."""

import math

import numpy as np

from _fakes import OneFrameMat
from pacavatar.config import SessionConfig
from pacavatar.devices.belt.base import NullBelt
from pacavatar.msgs import WheelCommand
from pacavatar.nodes.assembly import CalibrationScript
from pacavatar.nodes.operator import OperatorNode
from pacavatar.perceive.pressure import MatCalibration, OperatorCalibration


def test_rest_commands_zero_while_leaning_and_drive_restores_equation_1():
    out: list = []
    node = OperatorNode(OneFrameMat(), NullBelt(), lambda topic, msg: out.append((topic, msg)), lambda: 1.0)
    cal = OperatorCalibration(0.0, 0.0, 0.45, 0.1, 0.45, 0.1, 0.0)
    node.load_calibration(MatCalibration(curve="linear"), cal)
    node.begin_phase("drive", 10.0)
    node.tick_mat()

    def last_cmd() -> WheelCommand:
        return [m for t, m in out if isinstance(m, WheelCommand)][-1]

    assert node.clutch_drive is True  # the default: today's behaviour
    node.tick_control()
    driving = last_cmd()
    assert driving.left_pwm > 0 and driving.right_pwm > 0
    node.set_clutch(False)
    node.tick_control()
    assert (last_cmd().left_pwm, last_cmd().right_pwm) == (0, 0)
    node.set_clutch(False)  # no change: no second event
    node.set_clutch(True)
    node.tick_control()
    assert (last_cmd().left_pwm, last_cmd().right_pwm) == (driving.left_pwm, driving.right_pwm)
    clutch = [m.detail for t, m in out if getattr(m, "kind", "") == "operator.clutch"]
    assert clutch == ["rest", "drive"]


def test_next_ends_the_phase_now_and_driving_still_ends_on_time():
    sc = SessionConfig(duration_s=60.0)
    s = CalibrationScript.for_session(sc)
    assert s.request_next(0.0) is False  # nothing started yet
    assert [st.phase for st in s.due(0.0)] == ["empty"]
    assert [st.phase for st in s.due(1.0)] == ["neutral"]
    timed_forward = s.steps[2].t_s
    # the posture is sampled from 45 % of the 4 s phase (1.8 s) on: NEXT needs 0.3 s of it
    assert s.request_next(1.0 + 2.0) is False
    assert s.request_next(1.0 + 2.2) is True
    assert math.isclose(s.steps[1].duration_s, 2.2)
    assert math.isclose(s.steps[2].t_s, timed_forward - 1.8)
    assert [st.phase for st in s.due(3.2)] == ["forward"]
    assert s.request_next(3.3) is False  # the forward phase has only just begun: not sampled yet
    assert s.steps[-1].t_s + s.steps[-1].duration_s == 60.0  # driving ends when it would have
    for t in np.arange(2.1, 60.0, 0.1):
        s.due(float(t))
    assert s.request_next(30.0) is False  # driving: NEXT means nothing
    assert math.isclose(sum(st.duration_s for st in s.steps), 60.0)
