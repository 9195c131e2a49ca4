"""The display end to end in Debian's Chromium (headless, driven by Playwright).

A hub fed with real messages is served by uvicorn on 127.0.0.1 (ephemeral port) in a thread; the
page must show the camera frames as they change, the status texts, send ARM and STOP to the
callbacks, send the mouse over the view as gaze points (at most ~60 Hz), and draw a gaze marker
where gaze data says. The screenshot goes to the test's tmp dir (or ``$PACAVATAR_SCREENSHOT_DIR``).

CI installs Chromium with ``scripts/ci_browser_setup.sh``; never ``playwright install``.
"""

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import simplejpeg
from playwright.sync_api import sync_playwright

from _browser import ARGS, CHROMIUM, needs_chromium
from _fakes import base_state
from _live import wait_for
from pacavatar.bus import keys
from pacavatar.msgs import BeltPattern, CameraFrame, CenterOfGravity, Event, GazeSample, Odometry
from pacavatar.ui.hub import DisplayHub, DisplayHubConfig
from pacavatar.ui.server import ServerThread, create_app

pytestmark = [needs_chromium, pytest.mark.slow]

W, H = 320, 240


def frame_jpeg(rgb: tuple[int, int, int]) -> bytes:
    img = np.empty((H, W, 3), np.uint8)
    img[:] = rgb
    img[H // 2 - 10 : H // 2 + 10, :, :] = 255  # a white band, so it is a picture, not a fill
    return simplejpeg.encode_jpeg(img, 90, "RGB")


class Calls:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.arm: list[str] = []
        self.stop: list[str] = []
        self.gaze: list[tuple[float, float, float]] = []  # (wall s, x, y)
        self.takeover: list[str] = []

    def on_gaze(self, x: float, y: float) -> None:
        with self.lock:
            self.gaze.append((time.monotonic(), x, y))


def feed(hub: DisplayHub) -> None:
    t = 5.2
    hub.on_message(keys.EVENTS, Event(t_s=5.0, kind="operator.phase", detail="forward", source="operator"))
    hub.on_message(keys.EVENTS, Event(t_s=5.0, kind="safety.armed", source="safety"))
    hub.on_message(keys.OPERATOR_COG, CenterOfGravity(t_s=t, x_m=0.02, y_m=0.05, total_load=900.0))
    hub.on_message(
        keys.BELT_PATTERN, BeltPattern(t_s=t, intensities=np.array([255, 128, 0, 0, 0, 0, 0, 128], np.uint8))
    )
    hub.on_message(keys.BASE_ODOM, Odometry(t_s=t, x_m=0.0, y_m=0.0, theta_rad=0.0, v_mps=0.25, omega_radps=0.0))
    hub.on_message(
        keys.BASE_STATE,
        base_state(t, battery_charge_mah=2022),  # 75 % of 2696 mAh
    )
    hub.set_link("connected", 42.0)
    hub.set_session_info(profile="healthy", seed=0)


@pytest.fixture
def served():
    calls = Calls()
    hub = DisplayHub(
        DisplayHubConfig(phase_durations_s=(("forward", 2.5),), link_stale_ms=60_000.0),
        on_arm=lambda s: calls.arm.append(s),
        on_stop=lambda r: calls.stop.append(r),
        on_gaze=calls.on_gaze,
    )
    hub.connect_takeover(lambda source: calls.takeover.append(source))
    feed(hub)
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=5.2, width=W, height=H, jpeg=frame_jpeg((200, 20, 20)), seq=1))
    server = ServerThread(create_app(hub)).start()
    yield hub, server, calls
    server.stop()


@pytest.fixture
def page():
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport=VIEW)
        yield pg
        browser.close()


CENTRE_PIXEL = """() => {
  const img = document.getElementById('camera');
  const c = document.createElement('canvas');
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d');
  g.drawImage(img, 0, 0);
  return Array.from(g.getImageData(10, 10, 1, 1).data.slice(0, 3));
}"""


VIEW = {"width": 1600, "height": 900}


def test_display_in_chromium(served, page, tmp_path):
    hub, server, calls = served
    page.goto(server.url)

    # -- the camera view shows the frames as they come ------------------------------------------
    page.wait_for_function("() => Number(document.getElementById('camera').dataset.frames || 0) >= 1", timeout=10_000)
    r, g, b = page.evaluate(CENTRE_PIXEL)
    assert r > 150 and g < 80 and b < 80, (r, g, b)
    assert page.locator("#no-camera").is_hidden()
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=5.3, width=W, height=H, jpeg=frame_jpeg((20, 20, 200)), seq=2))
    page.wait_for_function("() => Number(document.getElementById('camera').dataset.frames) >= 2", timeout=5_000)
    r, g, b = page.evaluate(CENTRE_PIXEL)
    assert b > 150 and r < 80, (r, g, b)

    # -- the status texts -----------------------------------------------------------------------
    page.wait_for_function("() => document.getElementById('rtt').textContent === '42 ms'", timeout=5_000)
    assert page.locator("#safety").inner_text() == "ARMED"
    assert page.locator("#link").inner_text() == "connected"
    assert page.locator("#instruction-big").inner_text() == "Lean forward"
    assert "comfortable" in page.locator("#instruction-small").inner_text()
    assert page.locator("#instruction-step").inner_text() == "Calibration 3 of 6"
    assert page.locator("#speed").inner_text() == "0.25 m/s"
    assert page.locator("#battery").inner_text().startswith("75 %")
    assert page.locator("#base").inner_text() == "SAFE"
    assert page.locator("#belt [data-motor='0']").get_attribute("data-intensity") == "255"
    assert page.locator("#belt [data-motor='2']").get_attribute("data-intensity") == "0"
    assert "safety.armed" in page.locator("#events").inner_text()
    # the lean dot: x 0.02 / 0.08 to the right, y 0.05 / 0.08 forward (up on the screen)
    assert float(page.locator("#cog-dot").get_attribute("cx")) == pytest.approx(25.0, abs=0.1)
    assert float(page.locator("#cog-dot").get_attribute("cy")) == pytest.approx(-62.5, abs=0.1)

    # -- the safety state changes on the page when the robot stops ------------------------------
    hub.on_message(keys.EVENTS, Event(t_s=5.4, kind="safety.stop", detail="bumper pressed", source="safety"))
    page.wait_for_function("() => document.getElementById('safety').textContent === 'STOPPED'", timeout=5_000)
    assert page.locator("#safety-reason").inner_text() == "bumper pressed"

    # -- a gaze marker where gaze data says -----------------------------------------------------
    assert page.locator("#gaze-marker").is_hidden()
    hub.on_message(keys.OPERATOR_GAZE, GazeSample(t_s=5.45, x=0.75, y=0.25))
    page.wait_for_selector("#gaze-marker", state="visible", timeout=5_000)
    mk = page.locator("#gaze-marker").bounding_box()  # gaze is normalised to the whole page
    assert mk["x"] + mk["width"] / 2 == pytest.approx(0.75 * VIEW["width"], abs=3)
    assert mk["y"] + mk["height"] / 2 == pytest.approx(0.25 * VIEW["height"], abs=3)
    # the camera view and the targets sit where the hub's layout says
    lay = hub.status()["dwell"]["layout"]
    box = page.locator("#view").bounding_box()
    assert box["x"] == pytest.approx(lay["camera"]["x"] * VIEW["width"], abs=2)
    assert box["width"] == pytest.approx(lay["camera"]["w"] * VIEW["width"], abs=2)
    for t in lay["targets"]:
        if t["point"] or t["name"] == "go":
            continue  # the floor shows only in waypoint mode, GO only with a proposed waypoint
        tb = page.locator(f"#target-{t['name']}").bounding_box()
        assert tb["y"] == pytest.approx(t["rect"]["y"] * VIEW["height"], abs=2), t["name"]
        assert tb["height"] > 100  # large targets

    shots = Path(os.environ.get("PACAVATAR_SCREENSHOT_DIR", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(shots / "display.png"))
    # at 900 px the map panel leaves room: the status rows and the clinician's buttons are inside the
    # side column, not cut off by it
    clipped = page.evaluate(
        """(sels) => sels.filter((sel) => {
          const r = document.querySelector(sel).getBoundingClientRect();
          for (let a = document.querySelector(sel).parentElement; a; a = a.parentElement) {
            if (getComputedStyle(a).overflow === 'visible') continue;
            const p = a.getBoundingClientRect();
            if (r.bottom > p.bottom + 1 || r.top < p.top - 1 || r.height === 0) return true;
          }
          return false; })""",
        ["#link", "#fps", "#arm", "#stop", "#map", "#mode-waypoint", "#speed", "#session", "#display-link"],
    )
    assert clipped == [], clipped

    # -- ARM and STOP reach the callbacks -------------------------------------------------------
    page.click("#arm")
    wait_for(lambda: calls.arm == ["clinician button"], 5.0, "the arm callback")
    page.wait_for_function(
        "() => document.getElementById('request-result').textContent.startsWith('ARM sent')", timeout=5_000
    )
    page.click("#stop")
    wait_for(lambda: calls.stop == ["STOP pressed on the display"], 5.0, "the stop callback")
    page.keyboard.press("Escape")
    wait_for(lambda: len(calls.stop) == 2, 5.0, "the stop from the Esc key")

    # -- the pointer over the whole page is sent as gaze, steadily, display-normalised -------------
    page.mouse.move(0.1 * VIEW["width"], 0.1 * VIEW["height"])
    page.mouse.move(0.25 * VIEW["width"], 0.5 * VIEW["height"], steps=30)

    def last_is(x: float, y: float) -> bool:
        with calls.lock:
            return bool(calls.gaze) and abs(calls.gaze[-1][1] - x) < 0.003 and abs(calls.gaze[-1][2] - y) < 0.003

    wait_for(lambda: last_is(0.25, 0.5), 5.0, "the pointer's last point")
    page.mouse.move(0.9 * VIEW["width"], 0.95 * VIEW["height"])  # over the side column and the targets too
    wait_for(lambda: last_is(0.9, 0.95), 5.0, "a point off the camera view")
    # a pointer at rest is still a gaze: samples go on at a steady rate, at most ~60 Hz
    with calls.lock:
        n0 = len(calls.gaze)
    time.sleep(1.0)
    with calls.lock:
        pts = calls.gaze[n0:]
    assert 15 <= len(pts) <= 65, f"{len(pts)} gaze points in 1 s from a resting pointer"
    assert all(abs(p[1] - 0.9) < 0.003 and abs(p[2] - 0.95) < 0.003 for p in pts)
    # off the page: nothing is sent (the server sees the gaze lost)
    page.mouse.move(0.5 * VIEW["width"], 0.5 * VIEW["height"])
    page.evaluate("() => document.documentElement.dispatchEvent(new MouseEvent('mouseleave'))")
    time.sleep(0.1)
    with calls.lock:
        n1 = len(calls.gaze)
    time.sleep(0.4)
    assert len(calls.gaze) == n1
    assert hub.status()["errors"]["bad_requests"] == 0


def test_who_holds_control_take_over_and_a_foreign_page_cannot_arm(served, page):
    """The page shows the lease holder and takes over; a page of another origin, in the same
    browser, cannot arm or stop the robot (ui/webguard.py), however it sends the request."""
    hub, server, calls = served
    hub.set_control("alice@pc1", mine=False, me="clinic@pc2")
    page.goto(server.url)
    page.wait_for_function("() => document.getElementById('control').textContent === 'alice@pc1'", timeout=10_000)
    assert page.locator("#takeover").is_visible()
    page.click("#takeover")
    wait_for(lambda: calls.takeover == ["clinician button"], 5.0, "the take-over callback")
    hub.set_control("clinic@pc2", mine=True, me="clinic@pc2")
    page.wait_for_function(
        "() => document.getElementById('control').textContent.startsWith('this display')", timeout=5_000
    )
    assert page.locator("#takeover").is_hidden()
    assert hub.status()["errors"]["bad_requests"] == 0

    foreign = ServerThread(create_app(DisplayHub())).start()  # another origin (another port)
    try:
        page.goto(foreign.url)
        target = server.url
        results = page.evaluate(
            """async (target) => {
              const out = [];
              const tries = [
                {method: "POST", mode: "no-cors", headers: {"Content-Type": "text/plain"}, body: "{}"},
                {method: "POST", mode: "no-cors", body: new URLSearchParams({source: "x"})},
                {method: "POST", headers: {"Content-Type": "application/json"}, body: "{}"},
              ];
              for (const path of ["api/arm", "api/stop", "api/takeover"]) {
                for (const t of tries) {
                  try { const r = await fetch(target + path, t); out.push(r.type + ":" + r.status); }
                  catch (e) { out.push("error"); }
                }
              }
              return out;
            }""",
            target,
        )
        time.sleep(0.3)
    finally:
        foreign.stop()
    assert calls.arm == [] and calls.stop == [] and calls.takeover == ["clinician button"], results
    # the simple requests reached the server and were refused there (Origin); the JSON ones died at
    # the browser's CORS preflight, which the server answers without any CORS permission
    assert hub.status()["errors"]["bad_requests"] >= 6
