"""DisplayHub: fed from a real bus with real messages, thread-safe, requests through callbacks."""

import json
import threading

import numpy as np
import pytest
import simplejpeg

from _fakes import base_state
from pacavatar.bus import keys
from pacavatar.bus.local import LocalBus
from pacavatar.msgs import BeltPattern, CameraFrame, CenterOfGravity, Event, GazeSample, Odometry
from pacavatar.perceive.pressure import OperatorCalibration
from pacavatar.ui.hub import PHASE_INSTRUCTIONS, DisplayHub, DisplayHubConfig


def jpeg(value: int, w: int = 32, h: int = 24) -> bytes:
    return simplejpeg.encode_jpeg(np.full((h, w, 3), value, np.uint8), 90, "RGB")


@pytest.fixture
def fed():
    bus = LocalBus()
    hub = DisplayHub(DisplayHubConfig(phase_durations_s=(("neutral", 4.0), ("forward", 2.5))))
    bus.subscribe_all(hub.on_message)
    return bus, hub


def test_empty_hub_status_is_json_and_says_nothing_yet():
    s = DisplayHub().status()
    json.dumps(s, allow_nan=False)
    assert s["camera"] is None and s["cog"] is None and s["belt"] is None and s["phase"] is None
    assert s["safety"]["armed"] is False and s["safety"]["summary"].startswith("STOPPED")
    assert s["link"]["state"] == "unknown"
    assert DisplayHub().frame() is None


def test_frames_keep_the_latest_jpeg_and_count(fed):
    bus, hub = fed
    for k in range(5):
        bus.publish(keys.CAMERA_IMAGE, CameraFrame(t_s=k / 15, width=32, height=24, jpeg=jpeg(40 * k), seq=k))
    seq, data = hub.frame()
    assert seq == 5 and hub.frame_seq == 5
    assert data == jpeg(160)
    cam = hub.status()["camera"]
    assert cam["width"] == 32 and cam["camera_seq"] == 4
    assert cam["fps"] == pytest.approx(15.0)


def test_raw_only_frames_are_counted_not_encoded(fed):
    bus, hub = fed
    bus.publish(keys.CAMERA_IMAGE, CameraFrame(t_s=0.0, width=4, height=4, rgb=np.zeros((4, 4, 3), np.uint8)))
    assert hub.frame() is None
    assert hub.status()["errors"]["frames_without_jpeg"] == 1


def test_cog_lean_uses_the_calibration_before_the_dead_zone(fed):
    bus, hub = fed
    cal = OperatorCalibration(
        neutral_x_m=0.01,
        neutral_y_m=-0.02,
        range_right_m=0.05,
        range_left_m=0.04,
        range_forward_m=0.06,
        range_back_m=0.05,
        dead_zone=0.12,
    )
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=1.0, x_m=0.03, y_m=-0.05, total_load=300.0, nx=0.3, ny=-0.5))
    before = hub.status()["cog"]
    assert before["calibrated"] is False
    assert before["lean_x"] == pytest.approx(0.03 / 0.08) and before["lean_y"] == pytest.approx(-0.05 / 0.08)
    hub.set_calibration(cal)
    c = hub.status()["cog"]
    assert c["calibrated"] is True and c["dead_zone"] == pytest.approx(0.12)
    assert c["lean_x"] == pytest.approx((0.03 - 0.01) / 0.05)  # to the right: range_right
    assert c["lean_y"] == pytest.approx((-0.05 + 0.02) / 0.05)  # back: range_back
    assert c["nx"] == pytest.approx(0.3) and c["ny"] == pytest.approx(-0.5)


def test_calibration_from_event_data(fed):
    bus, hub = fed
    data = dict(
        neutral_x_m=0.0,
        neutral_y_m=0.0,
        range_right_m=0.1,
        range_left_m=0.1,
        range_forward_m=0.1,
        range_back_m=0.1,
        dead_zone=0.2,
    )
    bus.publish(keys.EVENTS, Event(t_s=2.0, kind="operator.calibrated", detail="...", source="operator", data=data))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=2.0, x_m=0.05, y_m=0.0, total_load=1.0))
    c = hub.status()["cog"]
    assert c["calibrated"] and c["dead_zone"] == pytest.approx(0.2) and c["lean_x"] == pytest.approx(0.5)


def test_lean_is_clipped_to_the_circle(fed):
    bus, hub = fed
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=1.0, x_m=-1.0, y_m=5.0, total_load=1.0, valid=False))
    c = hub.status()["cog"]
    assert c["lean_x"] == -1.0 and c["lean_y"] == 1.0 and c["valid"] is False


def test_phase_instruction_and_progress_follow_the_session_clock(fed):
    bus, hub = fed
    bus.publish(keys.EVENTS, Event(t_s=1.0, kind="operator.phase", detail="neutral", source="operator"))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=2.0, x_m=0.0, y_m=0.0, total_load=1.0))
    p = hub.status()["phase"]
    assert p["instruction"] == PHASE_INSTRUCTIONS["neutral"][0] == "Sit relaxed"
    assert p["step"] == 2 and p["steps"] == 6 and p["show"] is True
    assert p["progress"] == pytest.approx(1.0 / 4.0)
    bus.publish(keys.EVENTS, Event(t_s=5.0, kind="operator.phase", detail="forward", source="operator"))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=9.0, x_m=0.0, y_m=0.0, total_load=1.0))
    p = hub.status()["phase"]
    assert p["instruction"] == "Lean forward" and "comfortable" in p["detail"]
    assert p["progress"] == 1.0  # clipped at the end of the phase
    # a phase whose length nobody gave: no progress bar, still the words
    hub.begin_phase("left", None, t_s=10.0)
    p = hub.status()["phase"]
    assert p["instruction"] == "Lean to your left" and p["progress"] is None


def test_drive_banner_shows_briefly(fed):
    bus, hub = fed
    bus.publish(keys.EVENTS, Event(t_s=16.0, kind="operator.phase", detail="drive", source="operator"))
    assert hub.status()["phase"]["show"] is True and hub.status()["phase"]["calibrating"] is False
    bus.publish(
        keys.BASE_ODOM,
        Odometry(t_s=16.0 + hub.config.drive_banner_s + 0.1, x_m=0, y_m=0, theta_rad=0, v_mps=0.2, omega_radps=-0.1),
    )
    s = hub.status()
    assert s["phase"]["show"] is False
    assert s["motion"]["v_mps"] == pytest.approx(0.2) and s["motion"]["omega_radps"] == pytest.approx(-0.1)


def test_safety_follows_the_safety_layer_events_and_base_flags(fed):
    bus, hub = fed
    bus.publish(keys.EVENTS, Event(t_s=1.0, kind="safety.armed", source="safety"))
    assert hub.status()["safety"]["summary"] == "ARMED"
    bus.publish(keys.EVENTS, Event(t_s=2.0, kind="safety.bump_stop", detail="bumper pressed", source="safety"))
    bus.publish(keys.BASE_STATE, base_state(2.0, bump_left=True))
    s = hub.status()["safety"]
    assert s["armed"] and s["bump_latched"] and s["bumper_pressed"] and "bump" in s["summary"]
    bus.publish(keys.EVENTS, Event(t_s=2.5, kind="safety.bump_released", source="safety"))
    bus.publish(keys.BASE_STATE, base_state(2.5, cliffs=(False, True, False, False)))
    s = hub.status()["safety"]
    assert not s["bump_latched"] and s["cliff"] and "cliff" in s["summary"]
    bus.publish(
        keys.EVENTS, Event(t_s=3.0, kind="safety.stop", detail="watchdog: no command for 300 ms", source="safety")
    )
    bus.publish(keys.BASE_STATE, base_state(3.0, wheel_drop_right=True))
    s = hub.status()["safety"]
    assert not s["armed"] and s["reason"] == "watchdog: no command for 300 ms" and s["wheel_drop"]
    assert s["summary"] == "STOPPED: watchdog: no command for 300 ms"


def test_set_safety_from_a_live_runner_replaces_the_events(fed):
    bus, hub = fed
    bus.publish(keys.EVENTS, Event(t_s=1.0, kind="safety.armed", source="safety"))
    hub.set_safety(armed=False, reason="operator liveliness lost")
    s = hub.status()["safety"]
    assert s["armed"] is False and s["reason"] == "operator liveliness lost" and s["source"] == "robot"


def test_base_battery_and_mode(fed):
    bus, hub = fed
    bus.publish(keys.BASE_STATE, base_state(1.0))
    b = hub.status()["base"]
    assert b["mode"] == "SAFE" and b["battery_pct"] == pytest.approx(50.0) and b["voltage_v"] == pytest.approx(15.2)
    bus.publish(keys.BASE_STATE, base_state(1.1, mode=7, battery_capacity_mah=0))
    b = hub.status()["base"]
    assert b["mode"] == "unknown (7)" and b["battery_pct"] is None


def test_belt_gaze_events_and_counts(fed):
    bus, hub = fed
    bus.publish(keys.BELT_PATTERN, BeltPattern(t_s=1.0, intensities=np.array([255, 0, 0, 0, 0, 0, 0, 90], np.uint8)))
    bus.publish(keys.OPERATOR_GAZE, GazeSample(t_s=1.0, x=0.25, y=0.75))
    for k in range(30):
        bus.publish(keys.EVENTS, Event(t_s=1.0 + k, kind="world.collision", detail=str(k)))
    s = hub.status()
    assert s["belt"]["intensities"] == [255, 0, 0, 0, 0, 0, 0, 90]
    assert len(s["events"]) == hub.config.max_events and s["events"][0]["detail"] == "29"  # newest first
    assert s["event_counts"]["world.collision"] == 30
    # the gaze is 29 s old by now: not drawn
    assert s["gaze"] is None
    bus.publish(keys.OPERATOR_GAZE, GazeSample(t_s=30.1, x=0.25, y=0.75))
    g = hub.status()["gaze"]
    assert g == {"seq": 2, "t_s": 30.1, "x": 0.25, "y": 0.75, "valid": True, "source": "bus"}


def test_wrong_payload_on_a_known_topic_is_counted_not_raised(fed):
    bus, hub = fed
    bus.publish(keys.OPERATOR_COG, {"not": "a cog"})
    bus.publish(keys.LIDAR_SCAN, object())  # a topic the display does not show: ignored quietly
    assert bus.handler_errors == 0
    assert hub.status()["errors"]["ignored_messages"] == 1


def test_non_finite_values_become_null():
    hub = DisplayHub()
    hub.on_message(keys.OPERATOR_COG, CenterOfGravity(t_s=0.5, x_m=float("nan"), y_m=0.0, total_load=float("inf")))
    hub.set_link("connected", float("nan"))
    s = hub.status()
    json.dumps(s, allow_nan=False)
    assert s["cog"]["x_m"] is None and s["cog"]["total_load"] is None and s["link"]["rtt_ms"] is None


def test_link_state_goes_lost_when_reports_stop():
    now = [100.0]
    hub = DisplayHub(DisplayHubConfig(link_stale_ms=500.0), wall=lambda: now[0])
    hub.set_link("connected", 12.5)
    assert hub.status()["link"] == {"state": "connected", "rtt_ms": 12.5, "detail": "", "age_s": 0.0}
    now[0] += 0.6
    link = hub.status()["link"]
    assert link["state"] == "lost" and "no link report" in link["detail"]
    hub.set_link("local")
    now[0] += 100.0
    assert hub.status()["link"]["state"] == "local"  # one process: nothing to go stale
    with pytest.raises(ValueError):
        hub.set_link("maybe")


def test_requests_reach_callbacks_and_failures_are_counted():
    got = []
    hub = DisplayHub(on_arm=lambda src: got.append(("arm", src)))
    assert hub.request_arm("clinician") is True
    assert hub.request_stop("why") is False  # nobody listens yet
    hub.connect_requests(on_stop=lambda r: got.append(("stop", r)), on_gaze=lambda x, y: got.append(("gaze", x, y)))
    assert hub.request_stop("why") is True
    assert hub.push_gaze(0.5, 0.25) is True
    assert got == [("arm", "clinician"), ("stop", "why"), ("gaze", 0.5, 0.25)]

    def broken(_):
        raise RuntimeError("queue full")

    hub.connect_requests(on_arm=broken)
    assert hub.request_arm() is False
    s = hub.status()
    assert s["requests"]["arm"] == 2 and s["requests"]["stop"] == 2 and s["requests"]["gaze"] == 1
    assert s["errors"]["callback_errors"] == 1
    assert s["requests"]["last"]["kind"] == "arm"
    with pytest.raises(ValueError):
        hub.push_gaze(float("nan"), 0.0)


def test_concurrent_feeding_and_reading_stays_consistent():
    hub = DisplayHub()
    n = 400
    frames = [jpeg(k % 250) for k in range(8)]
    errors = []

    def feed():
        for k in range(n):
            hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=k * 0.01, width=32, height=24, jpeg=frames[k % 8], seq=k))
            hub.on_message(keys.OPERATOR_COG, CenterOfGravity(t_s=k * 0.01, x_m=0.0, y_m=0.0, total_load=1.0))
            hub.on_message(keys.EVENTS, Event(t_s=k * 0.01, kind="x"))

    def read():
        try:
            last = 0
            for _ in range(n):
                s = hub.status()
                json.dumps(s, allow_nan=False)
                f = hub.frame()
                if f is not None:
                    assert f[0] >= last and f[1] in frames
                    last = f[0]
                hub.push_gaze(0.1, 0.2)
        except Exception as exc:  # noqa: BLE001 - any failure in the thread (assertion or hub error) is re-raised below
            errors.append(exc)

    threads = [
        threading.Thread(target=feed),
        threading.Thread(target=feed),
        threading.Thread(target=read),
        threading.Thread(target=read),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    s = hub.status()
    assert hub.frame_seq == 2 * n and s["event_counts"]["x"] == 2 * n and s["requests"]["gaze"] == 2 * n


def test_update_listeners_hear_new_frames_and_gaze_and_can_be_removed(fed):
    bus, hub = fed
    heard = []
    remove = hub.add_update_listener(lambda: heard.append(hub.frame_seq))

    def broken():
        raise RuntimeError("loop closed")

    hub.add_update_listener(broken)
    bus.publish(keys.CAMERA_IMAGE, CameraFrame(t_s=0.0, width=32, height=24, jpeg=jpeg(1)))
    bus.publish(keys.OPERATOR_GAZE, GazeSample(t_s=0.0, x=0.5, y=0.5))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=0.0, x_m=0.0, y_m=0.0, total_load=1.0))  # not a push
    assert heard == [1, 1]
    assert hub.status()["errors"]["listener_errors"] == 2 and bus.handler_errors == 0
    remove()
    bus.publish(keys.CAMERA_IMAGE, CameraFrame(t_s=0.1, width=32, height=24, jpeg=jpeg(2)))
    assert heard == [1, 1]


def test_a_phase_event_carrying_its_duration_wins_over_the_config(fed):
    bus, hub = fed  # the config says neutral lasts 4 s
    bus.publish(keys.EVENTS, Event(t_s=1.0, kind="operator.phase", detail="neutral", data={"duration_s": 2.0}))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=2.0, x_m=0.0, y_m=0.0, total_load=1.0))
    assert hub.status()["phase"]["progress"] == pytest.approx(0.5)
    bus.publish(keys.EVENTS, Event(t_s=2.0, kind="operator.phase", detail="neutral", data={"duration_s": "long"}))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=3.0, x_m=0.0, y_m=0.0, total_load=1.0))
    assert hub.status()["phase"]["progress"] == pytest.approx(0.25)  # not a number: the config's 4 s


def test_an_adaptive_phase_shows_its_steady_hold_instead_of_the_timer(fed):
    bus, hub = fed
    bus.publish(keys.EVENTS, Event(t_s=1.0, kind="operator.phase", detail="forward", data={"duration_s": 20.0}))
    bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=3.0, x_m=0.0, y_m=0.0, total_load=1.0))
    assert hub.status()["phase"]["progress"] == pytest.approx(0.1) and hub.status()["phase"]["hold"] is None
    hub.set_hold_progress(0.6)
    ph = hub.status()["phase"]
    assert ph["hold"] == pytest.approx(0.6) and ph["progress"] == pytest.approx(0.6)
    hub.set_hold_progress(7.0)
    assert hub.status()["phase"]["progress"] == 1.0  # clamped
    bus.publish(keys.EVENTS, Event(t_s=4.0, kind="operator.phase", detail="back", data={"duration_s": 20.0}))
    assert hub.status()["phase"]["hold"] == 0.0  # the next phase's hold starts again
    hub.set_hold_progress(None)
    assert hub.status()["phase"]["hold"] is None  # back to the timer


# -- dwell targets (ui/dwell.py through the hub) --------------------------------------------------
class Requests:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def connect(self, hub: DisplayHub) -> None:
        hub.connect_requests(
            on_arm=lambda s: self.calls.append(("arm", s)),
            on_stop=lambda r: self.calls.append(("stop", r)),
            on_next=lambda s: self.calls.append(("next", s)),
            on_clutch=lambda d: self.calls.append(("clutch", d)),
            on_mode=lambda m: self.calls.append(("mode", m)),
            on_waypoint=lambda u, v: self.calls.append(("waypoint", u, v)),
        )


def centre(hub: DisplayHub, name: str) -> tuple[float, float]:
    t = next(t for t in hub.status()["dwell"]["layout"]["targets"] if t["name"] == name)
    r = t["rect"]
    return r["x"] + r["w"] / 2, r["y"] + r["h"] / 2


def look(bus: LocalBus, t0: float, t1: float, x: float, y: float, valid: bool = True) -> float:
    """Gaze at 90 Hz and the mattress at 100 Hz on the bus from t0 to t1 (as a session sends them)."""
    n = int(round((t1 - t0) * 90))
    for k in range(n):
        t = t0 + k / 90
        bus.publish(keys.OPERATOR_GAZE, GazeSample(t_s=t, x=x, y=y, valid=valid))
    return t1


def test_dwell_on_targets_calls_the_requests_and_queues_events(fed):
    bus, hub = fed
    req = Requests()
    req.connect(hub)
    bus.publish(keys.EVENTS, Event(t_s=0.0, kind="operator.phase", detail="neutral", source="operator"))
    t = look(bus, 0.0, 1.5, *centre(hub, "next"))
    assert req.calls == [("next", "display dwell")]
    d = hub.status()["dwell"]
    assert d["enabled"]["next"] and d["activations"] == 1
    # the clutch toggles: rest, then (after leaving and coming back) drive
    t = look(bus, t, t + 1.3, 0.3, 0.3)  # the camera view: no target, and the refractory passes
    t = look(bus, t, t + 1.4, *centre(hub, "clutch"))
    assert req.calls[-1] == ("clutch", False)
    assert hub.status()["dwell"]["clutch"] == "rest"
    t = look(bus, t, t + 1.0, 0.3, 0.3)  # away until the refractory time has passed
    t = look(bus, t, t + 1.4, *centre(hub, "clutch"))
    assert req.calls[-1] == ("clutch", True)
    evs = hub.take_events()
    assert [(e.kind, e.detail) for e in evs] == [
        ("ui.dwell", "next"),
        ("ui.dwell", "clutch rest"),
        ("ui.dwell", "clutch drive"),
    ]
    assert all(e.source == "display" and e.data["delivered"] for e in evs)
    assert hub.take_events() == []


def test_stop_by_dwell_is_quicker_and_a_fill_is_shown(fed):
    bus, hub = fed
    req = Requests()
    req.connect(hub)
    look(bus, 0.0, 0.6, *centre(hub, "stop"))
    d = hub.status()["dwell"]
    assert d["locked"] == "stop" and 0.4 < d["fill"]["stop"] < 0.6  # (0.6 - 0.25) / 0.7 = 0.5
    assert d["dwell_ms"]["stop"] < d["dwell_ms"]["arm"]
    look(bus, 0.6, 1.0, *centre(hub, "stop"))
    assert req.calls == [("stop", "STOP by dwell on the display")]


def test_next_and_floor_are_live_only_when_they_mean_something(fed):
    bus, hub = fed
    req = Requests()
    req.connect(hub)
    bus.publish(keys.EVENTS, Event(t_s=0.0, kind="operator.phase", detail="drive", source="operator"))
    t = look(bus, 0.0, 3.0, *centre(hub, "next"))
    fx, fy = 0.3, 0.6  # on the camera view's floor
    t = look(bus, t, t + 3.0, fx, fy)
    assert req.calls == []  # NEXT after the calibration, the floor in lean mode: nothing
    d = hub.status()["dwell"]
    assert not d["enabled"]["next"] and not d["enabled"]["floor"]
    t = look(bus, t, t + 1.5, *centre(hub, "mode"))
    assert req.calls == [("mode", "waypoint")] and hub.status()["dwell"]["mode"] == "waypoint"
    assert not hub.status()["dwell"]["enabled"]["go"]  # nothing to confirm yet
    t = look(bus, t, t + 2.5, fx, fy)  # the refractory time, lock-on and dwell: a proposal only
    assert req.calls[-1][0] == "mode"
    d = hub.status()["dwell"]
    cam = d["layout"]["camera"]
    prop = d["selection"]["proposal"]
    assert prop["u"] == pytest.approx((fx - cam["x"]) / cam["w"], abs=1e-6)
    assert prop["v"] == pytest.approx((fy - cam["y"]) / cam["h"], abs=1e-6)
    assert d["enabled"]["go"] and d["waypoint"] is None
    t = look(bus, t, t + 2.5, *centre(hub, "go"))  # the refractory, then GO confirms: now the robot is sent
    assert req.calls[-1] == ("waypoint", pytest.approx(prop["u"]), pytest.approx(prop["v"]))
    d = hub.status()["dwell"]
    assert d["waypoint"]["u"] == pytest.approx(prop["u"]) and d["selection"]["proposal"] is None
    assert not d["enabled"]["go"]
    assert [e.detail for e in hub.take_events()][-2:] == ["floor", "go"]


def test_a_floor_proposal_expires_is_cleared_by_another_target_and_by_stop(fed):
    bus, hub = fed
    req = Requests()
    req.connect(hub)
    assert hub.request_mode("waypoint")
    fx, fy = 0.3, 0.6
    expire_s = hub.status()["dwell"]["selection"]["expire_ms"] / 1000
    # proposed, then looking at the floor ahead until it expires: GO goes away, nothing is sent
    t = look(bus, 0.0, 1.3, fx, fy)
    assert hub.status()["dwell"]["selection"]["proposal"] is not None
    t = look(bus, t, t + expire_s, 0.3, 0.1)  # the camera view above the floor
    d = hub.status()["dwell"]
    assert d["selection"]["proposal"] is None and d["selection"]["counts"]["expired"] == 1
    assert not d["enabled"]["go"]
    t = look(bus, t, t + 1.5, *centre(hub, "go"))  # GO after the expiry: disabled, nothing
    assert [c[0] for c in req.calls] == ["mode"]
    # a dwell on another target (the clutch) clears it
    t = look(bus, t, t + 1.3, fx, fy)
    assert hub.status()["dwell"]["selection"]["proposal"] is not None
    t = look(bus, t, t + 2.5, *centre(hub, "clutch"))  # the refractory, lock-on and dwell
    assert req.calls[-1] == ("clutch", False)
    assert hub.status()["dwell"]["selection"]["proposal"] is None
    t = look(bus, t, t + 2.5, *centre(hub, "go"))
    # the clinician's STOP clears it too; a new floor dwell elsewhere replaces it
    t = look(bus, t, t + 1.3, fx, fy)
    assert hub.status()["dwell"]["selection"]["proposal"] is not None
    assert hub.request_stop("stop pressed on the display")
    assert hub.status()["dwell"]["selection"]["proposal"] is None
    t = look(bus, t, t + 2.3, 0.3, 0.1)  # the refractory passes
    t = look(bus, t, t + 1.3, fx, fy)
    t = look(bus, t, t + 1.0, 0.3, 0.1)
    t = look(bus, t, t + 1.3, 0.5, 0.7)
    sel = hub.status()["dwell"]["selection"]
    assert sel["counts"]["replaced"] == 1 and sel["proposal"]["u"] > 0.5
    assert [c[0] for c in req.calls] == ["mode", "clutch", "stop"]  # never a waypoint


def test_gaze_lost_is_shown_and_looking_away_while_driving_stops(fed):
    bus, hub = fed
    req = Requests()
    req.connect(hub)
    look(bus, 0.0, 0.5, 0.3, 0.3)
    assert hub.status()["dwell"]["gaze_lost"] is False
    look(bus, 0.5, 0.8, float("nan"), float("nan"), valid=False)
    assert hub.status()["dwell"]["gaze_lost"] is True
    # not armed: looking away is allowed
    look(bus, 0.8, 4.0, float("nan"), float("nan"), valid=False)
    assert req.calls == []
    bus.publish(keys.EVENTS, Event(t_s=4.0, kind="safety.armed", source="safety"))
    look(bus, 4.0, 5.0, 0.3, 0.3)
    # the eye tracker goes quiet; the mattress goes on (time passes on the hub)
    for k in range(300):
        bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=5.0 + k / 100, x_m=0.0, y_m=0.0, total_load=900.0))
    assert req.calls == [("stop", "looked away from the display while driving")]
    assert [e.kind for e in hub.take_events()] == ["ui.look_away"]
    # in rest, the look-away does not stop (the patient is not driving)
    hub.request_clutch(False)
    look(bus, 8.0, 8.5, 0.3, 0.3)
    look(bus, 8.5, 12.0, 0.5, 1.5)
    assert req.calls[-1] == ("clutch", False)


def test_gaze_that_does_not_operate_and_clicks_on_targets(fed):
    bus, _ = fed
    hub = DisplayHub(DisplayHubConfig(gaze_operates=False))
    bus.subscribe_all(hub.on_message)
    req = Requests()
    req.connect(hub)
    look(bus, 0.0, 3.0, *centre(hub, "stop"))
    assert req.calls == [] and hub.status()["dwell"]["fill"]["stop"] == 0.0
    # the clinician's click does the same as a dwell, and says so
    assert hub.request_target("stop") is True
    assert hub.request_target("mode") is True
    assert hub.request_target("go") is False  # nothing proposed yet
    assert hub.request_target("floor", 0.3, 0.6) is True  # proposes
    assert [c[0] for c in req.calls] == ["stop", "mode"]
    assert hub.request_target("go") is True  # confirms: the waypoint is sent
    assert hub.request_target("next") is False  # not calibrating
    with pytest.raises(KeyError):
        hub.request_target("self_destruct")
    assert [c[0] for c in req.calls] == ["stop", "mode", "waypoint"]
    assert {e.kind for e in hub.take_events()} == {"ui.click"}


def test_a_layout_with_a_floor_needs_go_unless_the_floor_is_single_dwell():
    from pacavatar.ui.hub import DisplayLayout, default_layout
    from pacavatar.ui.proposal import ProposalConfig

    lay = default_layout()
    no_go = DisplayLayout(camera=lay.camera, targets=tuple(t for t in lay.targets if t.name != "go"))
    with pytest.raises(ValueError, match="'go'"):
        DisplayHubConfig(layout=no_go)
    hub = DisplayHub(DisplayHubConfig(layout=no_go, proposal=ProposalConfig(two_step=False)))
    req = Requests()
    req.connect(hub)
    assert hub.request_mode("waypoint") and hub.request_target("floor", 0.3, 0.6)  # the old floor: sent at once
    assert [c[0] for c in req.calls] == ["mode", "waypoint"]
