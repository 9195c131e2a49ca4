"""pacavatar watch: the simulated session paced to a (fake or real) wall clock behind the display."""

import time

import pytest
from fastapi.testclient import TestClient

from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import Event, GazeSample
from pacavatar.nodes import watch
from pacavatar.nodes.session import Session
from pacavatar.nodes.watch import PacedSession, WatchConfig, make_hub, phase_durations
from pacavatar.ui.hub import DisplayHub, DisplayHubConfig
from pacavatar.ui.server import create_app
from pacavatar.ui.webguard import WebGuard


def light(duration_s: float, **kw) -> SystemConfig:
    """A session cheap enough for a test: direct simulation, no SLAM, no cognition."""
    return SystemConfig(
        session=SessionConfig(duration_s=duration_s, devices="sim", run_slam=False, run_cognition=False, **kw)
    )


class FakeWall:
    """A wall clock that moves only when the pacer waits (and when a test says so)."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.waits: list[float] = []
        self.on_wait = None

    def __call__(self) -> float:
        return self.now

    def wait(self, dt: float) -> bool:
        self.waits.append(dt)
        self.now += dt
        if self.on_wait is not None:
            self.on_wait()
        return False


def paced(cfg: SystemConfig, speed: float, hub: DisplayHub | None = None, gaze: str = "sim"):
    wall = FakeWall()
    session = Session(cfg)
    hub = hub or make_hub(cfg, WatchConfig(gaze=gaze))
    p = PacedSession(session, hub, WatchConfig(speed=speed, gaze=gaze), wall=wall, wait=wall.wait)
    return p, session, hub, wall


def test_phase_durations_match_the_session_script():
    cfg = light(40.0, calib_neutral_s=3.0, calib_lean_s=2.0)
    script = Session(cfg).operator_side.script.steps
    want = {s.phase: s.duration_s for s in script if s.phase != "settle"}
    assert dict(phase_durations(cfg.session)) == pytest.approx(want)


@pytest.mark.parametrize("speed", [0.5, 1.0, 4.0])
def test_simulated_time_tracks_the_wall_clock_times_speed(speed):
    cfg = light(3.0)
    p, session, hub, wall = paced(cfg, speed)
    seen = []
    real_step = session.world.step  # the test watches the steps the paced scheduler takes

    def spy(dt):
        seen.append((session.clock.now() + dt, wall.now))
        real_step(dt)

    session.world.step = spy
    t0 = wall.now
    assert p.run() is not None and p.error is None
    # at every world step the wall clock had reached the step's simulated time / speed
    # (the pacer takes its reference at simulated time 0, when the first step is asked for)
    assert len(seen) > 100
    for sim_s, wall_s in seen:
        assert wall_s - t0 == pytest.approx(sim_s / speed, abs=1e-6)
    assert wall.now - t0 == pytest.approx(3.0 / speed, abs=1e-6)
    assert p.lag_resyncs == 0
    assert hub.status()["session"]["state"] == "ended"


def test_a_slow_simulation_does_not_sprint_to_catch_up():
    cfg = light(2.0)
    p, session, hub, wall = paced(cfg, 1.0)
    real_step = session.world.step  # the test watches the steps the paced scheduler takes
    stalls = []

    def stalling_step(dt):
        if not stalls and session.clock.now() >= 0.5:
            stalls.append(session.clock.now())
            wall.now += 3.0  # the machine froze for 3 s of wall time
        real_step(dt)

    session.world.step = stalling_step
    p.run()
    assert p.lag_resyncs == 1
    # after the stall it went back to waiting between steps (paced), not running flat out
    waits_after = [w for w in wall.waits[len(wall.waits) // 2 :] if w > 0]
    assert len(waits_after) > 10
    assert wall.now - 1000.0 == pytest.approx(2.0 + 3.0, abs=0.1)


def test_arm_and_stop_from_the_page_reach_the_robot_on_the_session_thread():
    cfg = light(9.0, calib_neutral_s=1.0, calib_lean_s=1.0, calib_lean_holds=1)  # arms when driving starts (7 s)
    p, session, hub, wall = paced(cfg, 1.0)
    events: list[Event] = []
    session.bus.subscribe(keys.EVENTS, lambda _t, ev: events.append(ev))
    done = set()

    def clinician():
        t = session.clock.now()
        if t >= 7.5 and "stop" not in done:
            done.add("stop")
            assert hub.request_stop("clinician pressed STOP")
        if t >= 8.0 and "arm" not in done:
            done.add("arm")
            assert hub.request_arm("clinician")

    wall.on_wait = clinician
    p.run()
    stops = [e for e in events if e.kind == "safety.stop"]
    arms = [e for e in events if e.kind == "safety.armed"]
    assert [e.detail for e in stops] == ["clinician pressed STOP"]
    assert 7.5 <= stops[0].t_s <= 7.55
    assert (
        len(arms) == 2 and arms[0].t_s == pytest.approx(7.0, abs=0.1) and 8.0 <= arms[1].t_s <= 8.05
    )  # the script's arm, then the clinician's
    s = hub.status()
    assert s["safety"]["armed"] is True and s["event_counts"]["safety.stop"] == 1
    assert s["cog"]["calibrated"] is True  # the calibration reached the lean indicator


def test_mouse_gaze_goes_through_the_operator_node_onto_the_bus():
    cfg = light(3.0)
    p, session, hub, wall = paced(cfg, 1.0, gaze="mouse")
    seen: list[GazeSample] = []
    session.bus.subscribe(keys.OPERATOR_GAZE, lambda _t, g: seen.append(g))
    pushed = []

    def mouse():
        t = session.clock.now()
        if t >= 1.0 and not pushed:
            pushed.append(t)
            assert hub.push_gaze(0.3, 0.7)

    wall.on_wait = mouse
    p.run()
    assert [(g.x, g.y) for g in seen] == [(0.3, 0.7)]
    assert seen[0].t_s == pytest.approx(pushed[0], abs=0.02)  # stamped on the session clock
    assert hub.status()["requests"]["gaze"] == 1


def test_sim_gaze_mode_says_the_mouse_is_not_used():
    p, session, hub, wall = paced(light(1.0), 1.0)
    assert hub.push_gaze(0.5, 0.5) is False


def test_threaded_watch_serves_and_stops_promptly():
    cfg = light(600.0)
    hub = DisplayHub(DisplayHubConfig(phase_durations_s=phase_durations(cfg.session)))
    p = PacedSession(Session(cfg), hub, WatchConfig(speed=1.0)).start()
    client = TestClient(create_app(hub, guard=WebGuard("testserver", 80)))
    deadline = time.monotonic() + 10.0
    while client.get("/api/status").json()["camera"] is None:
        assert time.monotonic() < deadline, "no camera frame reached the display"
        time.sleep(0.05)
    s = client.get("/api/status").json()
    assert s["link"]["state"] == "local" and s["session"]["speed"] == 1.0
    assert s["phase"]["name"] == "empty" and s["phase"]["instruction"] == "Please wait"
    t0 = time.monotonic()
    p.stop()
    assert p.join(5.0), "the session thread did not stop"
    assert time.monotonic() - t0 < 2.0
    assert p.result is None and p.error is None
    assert hub.status()["session"]["state"] == "stopped"
    assert hub.status()["t_s"] < 5.0  # paced: nowhere near the 600 s it would reach flat out


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--speed", "0"], "speed"),
        (["--speed", "nan"], "speed"),
        (["--port", "70000"], "port"),
        (["--profile", "no-such-patient"], "no-such-patient"),
        (["--duration", "-5"], "duration_s"),
        (["--host", "0.0.0.0"], "--insecure"),
        (["--host", "192.168.1.20", "--port", "0"], "not loopback"),
    ],
)
def test_bad_command_lines_give_one_line_and_exit_2(capsys, argv, words):
    assert watch.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("pacavatar watch: error:") and words in err


def test_main_runs_a_short_session_to_its_end(capsys):
    rc = watch.main(["--port", "0", "--duration", "1.5", "--speed", "10", "--exit-at-end", "--seed", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.startswith("display: http://127.0.0.1:") and "seed 3" in out


def test_a_non_loopback_host_is_served_only_with_insecure_and_warned_about(capsys):
    rc = watch.main(
        ["--host", "0.0.0.0", "--insecure", "--port", "0", "--duration", "0.5", "--speed", "10", "--exit-at-end"]
    )
    captured = capsys.readouterr()
    assert rc == 0 and captured.out.startswith("display: http://0.0.0.0:")
    assert "pacavatar: warning: INSECURE: the display" in captured.err


def test_a_port_in_use_is_one_clear_error(capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert watch.main(["--port", str(port), "--duration", "1", "--exit-at-end"]) == 1
    assert f"cannot serve on 127.0.0.1:{port}" in capsys.readouterr().err


def test_next_clutch_mode_and_waypoint_from_the_display_reach_the_session_thread():
    cfg = light(12.0, calib_neutral_s=2.0, calib_lean_s=1.5, calib_lean_holds=1)
    p, session, hub, wall = paced(cfg, 1.0, gaze="mouse")
    assert p.hub.config.gaze_operates is True  # the pointer is the gaze: it dwells on the targets
    events: list[Event] = []
    session.bus.subscribe(keys.EVENTS, lambda _t, ev: events.append(ev))
    done = set()
    timed_forward = session.operator_side.script.steps[2].t_s

    def clinician():
        t = session.clock.now()
        if t >= 2.3 and "next" not in done:  # 1.3 s into the 2 s neutral phase (sampled from 0.9 s)
            done.add("next")
            assert hub.request_target("next")
        if t >= 9.5 and "clutch" not in done:
            done.add("clutch")
            assert hub.request_target("clutch")
            assert hub.request_target("mode")
            assert hub.request_target("floor", 0.3, 0.6)  # proposes (ui/proposal.py)
            assert not [h for h in p.handled if h[1] == "waypoint"]
            assert hub.request_target("go")  # confirms: the waypoint goes to the session

    wall.on_wait = clinician
    p.run()
    phases = [(e.detail, e.t_s) for e in events if e.kind == "operator.phase"]
    forward = next(t for ph, t in phases if ph == "forward")
    assert forward < timed_forward - 0.5 and forward == pytest.approx(2.4, abs=0.15)  # NEXT ended neutral early
    assert session.operator.clutch_drive is False
    assert [h[1] for h in p.handled] == ["next", "clutch", "mode", "waypoint"]
    assert p.handled[0][2] is True
    clicks = [e.detail for e in events if e.kind == "ui.click"]
    assert clicks == ["next", "clutch rest", "mode waypoint", "floor", "go"]  # the display's events, on the bus
    assert [e.detail for e in events if e.kind == "operator.clutch"] == ["rest"]
    assert not make_hub(cfg, WatchConfig(gaze="sim")).config.gaze_operates  # the patient's sim gaze: never


def test_an_adaptive_calibration_shows_the_steady_hold_on_the_progress_bar():
    """The adaptive script ends a phase on a steady hold, not on a timer: the display's bar is
    the hold's progress (``CalibrationScript.hold_progress``), which reaches full as phases end."""
    cfg = light(12.0, calib_script="adaptive", calib_lean_holds=1)
    p, session, hub, wall = paced(cfg, 1.0)
    seen: list[tuple[str, float | None, float | None]] = []

    def watch():
        ph = hub.status()["phase"]
        if ph is not None and ph["calibrating"] and ph["name"] != "empty":
            seen.append((ph["name"], ph["hold"], ph["progress"]))

    wall.on_wait = watch
    p.run()
    holds = [h for _, h, _ in seen]
    assert seen and all(h is not None for h in holds)  # every posture phase shows its hold
    assert all(prog == h for _, h, prog in seen)  # ...as the bar
    assert max(holds) > 0.8 and min(holds) < 0.2  # it grows within a phase, and starts again
    assert any(by == "hold" for _, by in session.operator_side.script.ended_by)


def test_the_timed_calibration_keeps_its_timer_on_the_bar():
    cfg = light(6.0)
    p, _, hub, wall = paced(cfg, 1.0)
    seen = []
    wall.on_wait = lambda: seen.append(hub.status()["phase"])
    p.run()
    cal = [ph for ph in seen if ph is not None and ph["calibrating"]]
    assert cal and all(ph["hold"] is None and ph["progress"] is not None for ph in cal)
