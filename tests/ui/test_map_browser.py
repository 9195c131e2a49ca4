"""The map panel in Debian's Chromium (headless, Playwright): the grid, the GNG, the robot and the
planned path drawn on the map canvas, the path over the camera view, the mode buttons and a
target clicked on the floor reaching their callbacks. The screenshot goes to the test's tmp dir
(or ``$PACAVATAR_SCREENSHOT_DIR``)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from tests.ui.test_browser import H, W, frame_jpeg

from _browser import ARGS, CHROMIUM, needs_chromium
from _live import wait_for
from pacavatar.bus import keys
from pacavatar.msgs import CameraFrame, OccupancyGrid, PerceptualGraph, Pose2D, SlamMap
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.server import ServerThread, create_app

pytestmark = [
    needs_chromium,
    pytest.mark.slow,
]

MAP_PIXEL = """([x, y]) => Array.from(
  document.getElementById('map').getContext('2d').getImageData(x, y, 1, 1).data.slice(0, 3))"""


def feed(hub: DisplayHub) -> None:
    d = np.full((60, 90), -1, dtype=np.int8)  # 4.5 m x 3 m, the west two thirds explored
    d[:, :60] = 0
    d[[0, -1], :60] = 100
    d[:, 0] = 100
    hub.on_message(keys.SLAM_MAP, SlamMap(1.0, OccupancyGrid(d, 0.05, (-0.5, -1.5))))
    for k in range(20):
        hub.on_message(keys.SLAM_POSE, Pose2D(1.0 + 0.1 * k, 0.05 * k, 0.0, 0.0))
    xs = np.linspace(0.0, 2.0, 6)
    nodes = np.array([[x, y] for y in (-0.8, 0.0, 0.8) for x in xs])
    edges = np.array([(i, i + 1) for i in range(len(nodes) - 1) if (i + 1) % 6])
    hub.on_message(keys.COGNITION_GRAPH, PerceptualGraph(2.0, "map", nodes, edges, np.array([[1.5, 0.5]])))
    plan = {"t_s": 3.0, "mode": "waypoint", "state": "following", "goal": [1.9, 0.3],
            "path": [[0.95, 0.0], [1.9, 0.3]], "via": "direct", "length_m": 1.0, "detail": ""}  # fmt: skip
    hub.on_message(keys.OPERATOR_WAYPOINT, plan)
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=3.0, width=W, height=H, jpeg=frame_jpeg((90, 90, 90)), seq=1))


@pytest.fixture
def served():
    modes: list[str] = []
    targets: list[tuple[float, float]] = []
    hub = DisplayHub()
    hub.connect_requests(on_mode=modes.append, on_waypoint=lambda u, v: targets.append((u, v)))
    hub.set_camera_model(CameraModel())
    feed(hub)
    server = ServerThread(create_app(hub)).start()
    yield hub, server, modes, targets
    server.stop()


@pytest.fixture
def page():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1600, "height": 900})
        yield pg
        browser.close()


def image_rect(page) -> dict:
    """Where the image itself sits inside its element (object-fit: contain)."""
    box = page.locator("#camera").bounding_box()
    scale = min(box["width"] / W, box["height"] / H)
    w, h = W * scale, H * scale
    return {"x": box["x"] + (box["width"] - w) / 2, "y": box["y"] + (box["height"] - h) / 2, "width": w, "height": h}


def test_map_panel_in_chromium(served, page, tmp_path) -> None:
    hub, server, modes, targets = served
    page.goto(server.url)
    page.wait_for_function("() => document.getElementById('map').dataset.gridSeq === '1'", timeout=10_000)
    page.wait_for_function("() => document.getElementById('map').dataset.nodes === '18'", timeout=5_000)
    assert page.locator("#map").get_attribute("data-plan") == "2"
    assert int(page.locator("#map").get_attribute("data-path-points") or 0) >= 10
    # the grid is drawn: the canvas is 360 x 240 for 4.5 m x 3 m (80 px/m), north up, origin (-0.5, -1.5)
    px = lambda x, y: page.evaluate(MAP_PIXEL, [round(80 * (x + 0.5)), round(240 - 80 * (y + 1.5))])  # noqa: E731
    assert min(px(-0.2, -1.2)) > 240  # explored free floor: white
    assert 150 < px(3.5, 0.5)[0] < 190  # unexplored: grey
    r, g, b = px(0.95, 0.0)  # the robot: red
    assert r > 180 and g < 90 and b < 90, (r, g, b)
    # the planned path over the camera view
    page.wait_for_function(
        "() => Number(document.getElementById('camera-path').dataset.points || 0) > 5", timeout=5_000
    )
    assert "driving to the target" in page.locator("#nav-state").inner_text()
    assert "WAYPOINT" in page.locator("#nav-mode").inner_text()
    shots = Path(os.environ.get("PACAVATAR_SCREENSHOT_DIR", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(shots / "display_map.png"))
    # the mode buttons and a target clicked on the floor (the page is in waypoint mode)
    page.click("#mode-lean")
    wait_for(lambda: modes == ["lean"], 5.0, "the lean mode request")
    page.wait_for_function("() => document.getElementById('camera').naturalWidth > 0", timeout=5_000)
    rect = image_rect(page)
    page.mouse.click(rect["x"] + 0.25 * rect["width"], rect["y"] + 0.7 * rect["height"])
    wait_for(lambda: len(targets) == 1, 5.0, "the waypoint request")
    assert targets[0] == pytest.approx((0.25, 0.7), abs=0.01)
