"""A whole watched session operated by gaze alone, in Debian's Chromium: the pointer is the gaze.

``pacavatar watch --gaze mouse`` (the same hub, session and server as ``watch.main`` builds, here in
process so the test can see the robot): the page sends the pointer's position over the whole page
as gaze, and the test only *moves* the pointer, never clicks. The calibration is advanced by a dwell
on NEXT, the robot stopped by a dwell on STOP, re-armed by a dwell on ARM, put in rest by the
clutch, and switched to waypoint mode, where a dwell on the camera view's floor proposes a waypoint
(a marker; nothing is sent) and a dwell on GO confirms it: only then does it go to the session.
What the robot did is asserted on the robot and the world themselves.

CI installs Chromium with ``scripts/ci_browser_setup.sh``; never ``playwright install``.
"""

import math
import os
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from _browser import ARGS, CHROMIUM, needs_chromium
from _live import wait_for
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.nodes.session import Session
from pacavatar.nodes.watch import PacedSession, WatchConfig, make_hub
from pacavatar.ui.server import ServerThread, create_app

VIEW = {"width": 1600, "height": 900}
SPEED = 1.0
T = 20.0  # seconds for a dwell to happen: on a loaded machine a stalled session loses the gaze and the dwell restarts

pytestmark = [
    needs_chromium,
    pytest.mark.slow,
    pytest.mark.realtime,  # paced to the wall clock: a dwell needs a steady second of it (conftest.py)
]


@pytest.fixture
def watched():
    cfg = SystemConfig(
        session=SessionConfig(
            duration_s=90.0, devices="sim", run_slam=False, run_cognition=False, gaze="none", calib_lean_holds=1
        )
    )
    # real time: the test is ``realtime`` and runs alone (conftest.py), so the page, the server and the
    # session have the two cores to themselves (it passed with a third process spinning on one core);
    # the pointer samples at ~50 Hz of session time, and every dwell time is as the patient would have it
    watch = WatchConfig(gaze="mouse", port=0, speed=SPEED)
    hub = make_hub(cfg, watch)
    paced = PacedSession(Session(cfg), hub, watch)
    server = ServerThread(create_app(hub), "127.0.0.1", 0).start()
    yield paced, hub, server
    paced.stop()
    paced.join(10.0)
    server.stop()


def test_a_session_by_gaze_alone(watched, tmp_path):
    paced, hub, server = watched
    session = paced.session
    robot = session.robot

    def wait(pred, timeout_s: float, what: str) -> None:
        wait_for(pred, timeout_s, lambda: f"{what} (dwell: {hub.status()['dwell']})")

    def sim_sleep(dt_s: float) -> None:
        """Wait ``dt_s`` seconds of session time."""
        t1 = hub.status()["t_s"] + dt_s
        wait(lambda: hub.status()["t_s"] >= t1, 5.0 + 2 * dt_s / SPEED, f"{dt_s} s of session time")

    def handled(request: str) -> list:
        return [h for h in list(paced.handled) if h[1] == request]

    def moved_since(p) -> float:
        q = session.world.pose()
        return math.dist((p.x_m, p.y_m), (q.x_m, q.y_m))

    def phase() -> str | None:
        p = hub.status()["phase"]
        return None if p is None else p["name"]

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport=VIEW)
        page.on("dialog", lambda d: d.dismiss())
        page.goto(server.url)
        page.wait_for_selector("#target-stop", timeout=15_000)
        paced.start()  # once the page is up (a browser starts slowly on a loaded machine)
        layout = hub.status()["dwell"]["layout"]
        rects = {t["name"]: t["rect"] for t in layout["targets"]}
        cam = layout["camera"]

        def look_at(name: str) -> None:
            r = rects[name]
            page.mouse.move((r["x"] + r["w"] / 2) * VIEW["width"], (r["y"] + r["h"] / 2) * VIEW["height"], steps=4)

        def look_at_view(u: float = 0.5, v: float = 0.3) -> None:
            page.mouse.move((cam["x"] + u * cam["w"]) * VIEW["width"], (cam["y"] + v * cam["h"]) * VIEW["height"])

        page.evaluate(
            """() => { window.maxFill = {};
              setInterval(() => { for (const el of document.querySelectorAll('.target')) {
                const f = Number(el.dataset.fill || 0), n = el.dataset.name;
                window.maxFill[n] = Math.max(window.maxFill[n] || 0, f); } }, 20); }"""
        )
        look_at_view()
        # -- the calibration, advanced by dwell on NEXT ------------------------------------------------
        wait(lambda: phase() == "neutral", 20.0, "the neutral phase")
        sim_sleep(1.0)  # NEXT is taken once the posture has been sampled (45 % of 4 s, + 0.3 s)
        look_at("next")
        wait(lambda: phase() == "forward", T, "NEXT by dwell ending the neutral phase")
        assert page.evaluate("() => window.maxFill.next") > 0.2  # the fill grew on the page
        t_forward = hub.status()["t_s"]
        assert t_forward < 1.0 + 4.0 - 0.5, (t_forward, hub.status()["dwell"], paced.lag_resyncs)  # before the timer
        assert handled("next") and handled("next")[0][2] is True
        look_at_view()
        wait(lambda: phase() == "back", 5.0, "the back phase (timed)")
        t_back = hub.status()["t_s"]
        sim_sleep(0.3)
        look_at("next")
        wait(lambda: phase() == "left", T, "NEXT by dwell ending the back phase")
        d = hub.status()["dwell"]
        assert hub.status()["t_s"] - t_back < 2.5 - 0.3, (d, handled("next"))  # shorter than the timed 2.5 s
        assert [h[2] for h in handled("next")] == [True, True]
        look_at_view()

        # -- driving: the script arms the robot when the calibration ends ----------------------------
        wait(lambda: robot.safety.state.armed, 25.0, "the robot armed at the start of driving")
        x0 = session.world.pose()
        wait(
            lambda: moved_since(x0) > 0.3,
            15.0,
            "the robot driven by leaning",
        )

        # -- STOP by dwell ---------------------------------------------------------------------------
        look_at("stop")
        wait(lambda: not robot.safety.state.armed, T, "STOP by dwell")
        assert "dwell" in robot.safety.state.reason
        look_at_view()
        sim_sleep(1.0)
        p = session.world.pose()
        sim_sleep(1.0)
        assert moved_since(p) < 0.02  # stopped

        # -- ARM by dwell, drive again ---------------------------------------------------------------
        look_at("arm")
        wait(lambda: robot.safety.state.armed, T, "ARM by dwell")
        look_at_view()
        p = session.world.pose()
        wait(
            lambda: moved_since(p) > 0.2,
            10.0,
            "driving again after ARM",
        )

        # -- the clutch in rest: armed, but leaning does nothing ------------------------------------
        sim_sleep(1.0)
        look_at("clutch")
        wait(lambda: not session.operator.clutch_drive, T, "the clutch in rest by dwell")
        look_at_view()
        sim_sleep(1.5)
        p = session.world.pose()
        sim_sleep(1.0)
        assert robot.safety.state.armed
        assert moved_since(p) < 0.02

        # -- waypoint mode, and a waypoint by dwell on the floor ------------------------------------
        look_at("mode")
        wait(lambda: bool(handled("mode")), T, "the mode switch by dwell")
        assert handled("mode")[-1][2] == "waypoint"
        page.wait_for_selector("#target-floor:not(.disabled)", timeout=5_000)
        sim_sleep(1.0)
        look_at_view(0.4, 0.8)
        wait(lambda: hub.status()["dwell"]["selection"]["proposal"] is not None, T, "a proposal by dwell on the floor")
        page.wait_for_selector("#proposal-marker", state="visible", timeout=5_000)
        page.wait_for_selector("#target-go:not(.disabled)", timeout=5_000)
        sim_sleep(0.5)
        assert not handled("waypoint")  # proposed only: the robot has not been sent anywhere
        look_at("go")
        wait(lambda: bool(handled("waypoint")), T, "the waypoint confirmed by dwell on GO")
        _, _, (u, v) = handled("waypoint")[-1]
        assert u == pytest.approx(0.4, abs=0.01) and v == pytest.approx(0.8, abs=0.01)
        page.wait_for_selector("#waypoint-marker", state="visible", timeout=5_000)
        page.wait_for_selector("#proposal-marker", state="hidden", timeout=5_000)
        assert page.evaluate("() => window.maxFill.go") > 0.2  # GO's fill grew on the page

        shots = Path(os.environ.get("PACAVATAR_SCREENSHOT_DIR", tmp_path))
        shots.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(shots / "display_dwell.png"))

        # -- every activation went on the bus as an event (recorded); no click was ever made --------
        wait(lambda: hub.status()["event_counts"].get("ui.dwell", 0) >= 8, 5.0, "the 8 dwell events on the bus")
        counts = hub.status()["event_counts"]
        dwelt = [e.detail for e in list(session.metrics.events) if e.kind == "ui.dwell"]  # what the recorder hears
        assert dwelt == ["next", "next", "stop", "arm", "clutch rest", "mode waypoint", "floor", "go"], " ".join(dwelt)
        assert counts.get("ui.click", 0) == 0
        assert hub.status()["requests"]["gaze"] > 100
        assert hub.status()["errors"]["bad_requests"] == 0
        browser.close()
