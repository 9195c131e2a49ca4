"""Camera frame to screen with the map panel on (issue 11's goal: p95 <= 100 ms at 15 Hz).

    .venv/bin/python bench/bench_map_display.py [--frames 150] [--nodes 200]

A DisplayHub fed like a session's (a 10 m x 10 m SLAM grid at 5 cm replaced every 2 s, the pose at
10 Hz, a perceptual GNG of ``--nodes`` nodes at 1 Hz, a planned path followed) is served on
127.0.0.1; Debian's Chromium (headless, Playwright) opens the page, whose map panel polls
``/api/map`` at 4 Hz and ``/api/status`` at 10 Hz (``map.js``) beside the WebSocket. Frames are
published at 15 Hz, each with its index in two flat blocks; the page stamps each frame it shows
(the image's ``load``) on the same wall clock (``Date.now()``) and reads the index back; the
latency is shown minus published, frame by frame (a skipped frame is not shown, not counted).
Run once with the map panel fed and once without map data (the panel idle) for comparison. Loopback only; about 25 s.
"""

from __future__ import annotations

import argparse
import statistics
import threading
import time

import numpy as np
import simplejpeg

from pacavatar.bus import keys
from pacavatar.msgs import CameraFrame, OccupancyGrid, PerceptualGraph, Pose2D, SlamMap
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.server import ServerThread, create_app

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]
W, H = 320, 240

STAMP = """() => {
  window.__shown = [];
  const img = document.getElementById('camera');
  const c = document.createElement('canvas');
  c.width = 320; c.height = 240;
  const g = c.getContext('2d', { willReadFrequently: true });
  img.addEventListener('load', () => {
    const t = Date.now();
    g.drawImage(img, 0, 0);
    const lo = g.getImageData(16, 16, 1, 1).data[0], hi = g.getImageData(48, 16, 1, 1).data[0];
    window.__shown.push([t, Math.floor(hi / 16) * 16 + Math.floor(lo / 16)]);
  });
}"""


def frames(n: int) -> list[bytes]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        img = rng.integers(0, 255, (H, W, 3), dtype=np.uint8) // 4 + np.uint8(k % 192)
        img[:32, :32] = (k % 16) * 16 + 8  # the frame's index, in two flat blocks JPEG keeps
        img[:32, 32:64] = (k // 16 % 16) * 16 + 8
        out.append(simplejpeg.encode_jpeg(img, 80, "RGB"))
    return out


def feeder(hub: DisplayHub, stop: threading.Event, n_nodes: int) -> None:
    """The map topics at their session rates until ``stop``."""
    rng = np.random.default_rng(1)
    d = np.full((200, 200), -1, dtype=np.int8)
    d[20:180, 20:180] = 0
    d[20, 20:180] = 100
    t0 = time.monotonic()
    k = 0
    nodes = rng.uniform(-3.5, 3.5, (n_nodes, 2))
    edges = np.array([(i, (i + j) % n_nodes) for j in (1, 7) for i in range(n_nodes)])
    hub.on_message(
        keys.OPERATOR_WAYPOINT,
        {"t_s": 0.0, "mode": "waypoint", "state": "following", "goal": [2.0, 0.5],
         "path": [[0.0, 0.0], [1.0, 0.8], [2.0, 0.5]], "via": "gng", "length_m": 2.5, "detail": ""},
    )  # fmt: skip
    while not stop.is_set():
        t = time.monotonic() - t0
        hub.on_message(keys.SLAM_POSE, Pose2D(t, 0.02 * k % 3.0, 0.0, 0.1))
        if k % 10 == 0:
            hub.on_message(keys.COGNITION_GRAPH, PerceptualGraph(t, "map", nodes, edges, nodes[:10]))
        if k % 20 == 0:
            hub.on_message(keys.SLAM_MAP, SlamMap(t, OccupancyGrid(d.copy(), 0.05, (-5.0, -5.0))))
        k += 1
        stop.wait(0.1)


def run(n_frames: int, with_map: bool, n_nodes: int) -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    hub = DisplayHub()
    hub.set_camera_model(CameraModel())
    server = ServerThread(create_app(hub)).start()
    stop = threading.Event()
    th = threading.Thread(target=feeder, args=(hub, stop, n_nodes), daemon=True) if with_map else None
    fs = frames(n_frames)
    published: list[float] = []
    try:
        if th is not None:
            th.start()
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(server.url)
            page.evaluate(STAMP)
            page.wait_for_function("() => document.getElementById('display-link').textContent === 'display: live'")
            time.sleep(1.0)  # the map panel has its first map and GNG
            next_t = time.monotonic()
            for k, jpeg in enumerate(fs):
                next_t += 1.0 / 15.0
                time.sleep(max(0.0, next_t - time.monotonic()))
                published.append(time.time() * 1000.0)
                hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=k / 15.0, width=W, height=H, jpeg=jpeg, seq=k))
            time.sleep(0.5)
            shown = page.evaluate("() => window.__shown")
            nodes_drawn = page.evaluate("() => document.getElementById('map').dataset.nodes")
            browser.close()
    finally:
        stop.set()
        server.stop()
    lat = sorted(t - published[i] for t, i in shown if 0 <= i < len(published))
    return {
        "published": len(published),
        "shown": len(shown),
        "p50_ms": statistics.median(lat),
        "p95_ms": lat[int(0.95 * (len(lat) - 1))],
        "max_ms": lat[-1],
        "gng_nodes_drawn": float(nodes_drawn or 0),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=150, help="frames published at 15 Hz")
    ap.add_argument("--nodes", type=int, default=200, help="perceptual GNG nodes on the map")
    a = ap.parse_args()
    print(f"{'map panel':<22}{'published':>10}{'shown':>7}{'p50 ms':>8}{'p95 ms':>8}{'max ms':>8}{'GNG drawn':>10}")
    for with_map in (True, False):
        r = run(a.frames, with_map, a.nodes)
        name = "fed (grid, GNG, plan)" if with_map else "idle (no map data)"
        print(
            f"{name:<22}{r['published']:>10}{r['shown']:>7}{r['p50_ms']:>8.1f}{r['p95_ms']:>8.1f}"
            f"{r['max_ms']:>8.1f}{r['gng_nodes_drawn']:>10.0f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
