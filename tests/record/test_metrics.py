"""SessionMetrics' speed and progress: the experiment's columns that keep slow driving from
counting as good steering."""

import math

import numpy as np
import pytest

from pacavatar.bus import keys
from pacavatar.msgs import Pose2D
from pacavatar.record.metrics import SessionMetrics
from pacavatar.world.geometry import Line


def _circle(r: float = 2.0, n: int = 720) -> Line:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return Line(np.c_[r * np.cos(a), r * np.sin(a)])


def _drive(m: SessionMetrics, r: float, v: float, t0: float, t1: float, rate_hz: float = 50.0) -> None:
    for t in np.arange(t0, t1 + 1e-9, 1.0 / rate_hz):
        a = v * (t - t0) / r
        m.on_message(
            keys.WORLD_POSE, Pose2D(t_s=float(t), x_m=r * math.cos(a), y_m=r * math.sin(a), theta_rad=a + math.pi / 2)
        )


def test_mean_speed_and_laps_on_a_circle_driven_at_a_known_speed():
    line = _circle(2.0)
    m = SessionMetrics(None, line)
    m.drive_started(10.0)
    _drive(m, 2.05, 0.3, 0.0, 10.0 - 0.02, rate_hz=50.0)  # before driving: not scored
    _drive(m, 2.05, 0.3, 10.0, 70.0)  # 60 s at 0.3 m/s on a circle of radius 2.05 (5 cm outside the line)
    s = m.finish(70.0)
    assert s.drive_s == pytest.approx(60.0)
    assert s.mean_speed_mps == pytest.approx(0.3, rel=1e-3)
    # progress is measured along the line (radius 2.0): 18 m driven at radius 2.05 is 18 * 2 / 2.05 m of line
    assert s.progress_laps == pytest.approx(18.0 * 2.0 / 2.05 / line.length_m, rel=2e-3)
    assert s.progress_laps == pytest.approx(s.progress_pct / 100.0)
    assert s.rms_m == pytest.approx(0.05, abs=1e-3)


def test_a_session_that_never_drove_has_no_speed_and_no_progress():
    m = SessionMetrics(None, _circle())
    s = m.finish(5.0)
    assert math.isnan(s.mean_speed_mps) and s.progress_laps == 0.0 and s.drive_s == 0.0


def _state(m: SessionMetrics) -> dict:
    keep = ("pose", "cog", "cmd", "cmd_sent", "sensitivity", "events", "base_modes", "line_seen", "slam_pose", "gaze")
    out = {k: list(getattr(m, k)) for k in keep}
    out |= {
        "belt": [(t, a.tolist()) for t, a in m.belt],
        "odom": list(m.odom),
        "last_frame": m.last_frame,
        "slam_map": m.slam_map,
        "collisions": m.collisions,
        "assist": (m.assist_level, m.min_clearance_m, m.assist_slow_downs, m.assist_stops),
    }
    return out


def test_each_stream_keeps_its_messages_and_a_message_of_another_type_is_only_counted():
    from pacavatar import msgs

    m = SessionMetrics(None, _circle())
    frame = msgs.CameraFrame(t_s=1.0, width=2, height=2)

    def state(t: float, mode: int) -> msgs.BaseState:
        return msgs.BaseState(t, mode, False, False, False, False, (False,) * 4, 0, 0, 14000, 0, 2000, 3000)

    good = [
        (keys.WORLD_POSE, Pose2D(1.0, 2.0, 0.0, 0.5)),
        (keys.OPERATOR_COG, msgs.CenterOfGravity(1.0, 0.01, 0.02, 500.0, 0.1, 0.2, True)),
        (keys.BASE_CMD, msgs.WheelCommand(1.0, 3, 40, 50)),
        (keys.BASE_CMD_SENT, msgs.WheelCommand(1.0, 3, 30, 35)),
        (keys.BELT_PATTERN, msgs.BeltPattern(1.0, np.arange(8, dtype=np.uint8))),
        (keys.OPERATOR_SENSITIVITY, {"t_s": 1.0, "gain": 1.5}),
        (keys.EVENTS, msgs.Event(1.0, "world.collision")),
        (keys.EVENTS, msgs.Event(1.1, "assist.slow_start")),
        (keys.EVENTS, msgs.Event(1.2, "assist.stop_start")),
        (keys.ROBOT_ASSIST, {"level": "stop", "min_clearance_m": 0.4}),
        (keys.ROBOT_ASSIST, {"level": "slow", "min_clearance_m": None}),
        (keys.BASE_STATE, state(1.0, 2)),
        (keys.BASE_STATE, state(1.1, 2)),  # the same mode: not a change
        (keys.BASE_STATE, state(1.2, 3)),
        (keys.OPERATOR_GAZE, msgs.GazeSample(1.0, 0.5, 0.5, True)),
        (keys.CAMERA_IMAGE, frame),
        (keys.SLAM_POSE, Pose2D(1.0, 0.1, 0.2, 0.3)),
        (keys.SLAM_MAP, "a map"),
        (keys.BASE_ODOM, msgs.Odometry(1.0, 0.1, 0.0, 0.0, 0.0, 0.0)),
        (keys.BASE_ODOM, msgs.Odometry(1.05, 0.2, 0.0, 0.0, 0.0, 0.0)),  # within 0.1 s: not kept
        (keys.BASE_ODOM, msgs.Odometry(1.1, 0.3, 0.0, 0.0, 0.0, 0.0)),
        (keys.LINE_OBSERVATION, {"t_s": 1.0, "visible": 1}),
    ]
    for topic, msg in good:
        m.on_message(topic, msg)
    s = _state(m)
    assert [len(s[k]) for k in ("pose", "cog", "cmd", "cmd_sent", "belt", "sensitivity", "events")] == [1] * 6 + [3]
    assert s["pose"][0][:4] == (1.0, 2.0, 0.0, 0.5) and s["pose"][0][4] == pytest.approx(0.0, abs=1e-3)
    assert s["sensitivity"] == [(1.0, 1.5, 0.0, 0.0)] and s["belt"] == [(1.0, list(range(8)))]
    assert s["base_modes"] == [(1.0, 2), (1.2, 3)] and [o[0] for o in s["odom"]] == [1.0, 1.1]
    assert s["line_seen"] == [(1.0, True)] and s["slam_pose"] == [(1.0, 0.1, 0.2, 0.3)] and len(s["gaze"]) == 1
    assert s["last_frame"] is frame and s["slam_map"] == "a map" and s["collisions"] == 1
    assert s["assist"] == ("slow", 0.4, 1, 1)
    wrong = Pose2D(2.0, 9.0, 9.0, 9.0)
    odd = [(topic, {"t_s": 2.0}) for topic, _ in good if not isinstance(_, dict)] + [
        (topic, wrong) for topic, _ in good if isinstance(_, dict) or topic in (keys.OPERATOR_COG,)
    ]
    odd = [(t, x) for t, x in odd if t not in (keys.CAMERA_IMAGE, keys.SLAM_MAP)]  # these keep whatever came
    before = _state(m)
    counts = dict(m.counts)
    for topic, msg in odd + [("no/such/topic", wrong)]:
        m.on_message(topic, msg)
    assert _state(m) == before
    assert m.counts["no/such/topic"] == 1 and sum(m.counts.values()) == sum(counts.values()) + len(odd) + 1
