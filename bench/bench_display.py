"""The display's costs: on the lockstep session, and camera frames to a WebSocket client.

    .venv/bin/python bench/bench_display.py [--sim-s 8] [--frames 45]

1. **Session overhead.** The DisplayHub is subscribed to every topic of the session's bus, so
   its ``on_message`` runs on the session's thread. The same short session (default config) runs
   alone, with a hub, and with a hub served to a WebSocket client (status at 10 Hz + frames).
2. **Hub calls.** Per-call cost of ``on_message`` (one message of each displayed kind) and of
   ``status()`` (built at 10 Hz per page).
3. **Camera frames to a client**, side by side in the same run: pacavatar's ``/ws`` (DisplayHub +
   FastAPI/uvicorn) and the Foxglove SDK's live WebSocket server (``foxglove.start_server``, the
   live view the project's recorder already feeds; it is a project dependency, so it runs from the
   main venv) sending the same JPEGs as ``foxglove.CompressedImage``. Frames are published at the
   camera rate (15 Hz), then at 120 Hz: frames the client got, and the latency from publish to the
   client's receipt (p50/p95). pacavatar sends only the latest frame (a slow page skips frames
   instead of queueing them).

4. **Camera frame to the screen** (with ``--screen``, in Debian's Chromium through Playwright): the
   page of ``ui/static`` served by the hub, frames published at 15 Hz; the latency from publish to
   the page's ``<img>`` having loaded the frame (the page's wall clock and ours are the same
   machine's). Whether the page has a map panel in this build is printed with it (issue 11's goal:
   p95 <= 100 ms at 15 Hz with the map panel on).

Loopback only; a few seconds per part.
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
import warnings

import numpy as np
import simplejpeg
from websockets.sync.client import connect

from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import BaseMode, BaseState, BeltPattern, CameraFrame, CenterOfGravity, Event, Odometry
from pacavatar.nodes.session import Session
from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.server import ServerThread, create_app

W, H = 320, 240  # the simulated camera's size


def frames(n: int) -> list[bytes]:
    """``n`` distinct JPEGs like the camera's (a floor and a red line, a block moving)."""
    rng = np.random.default_rng(0)
    base = rng.integers(90, 170, (H, W, 3), dtype=np.uint8)
    base[:, W // 2 - 12 : W // 2 + 12] = (200, 30, 30)
    out = []
    for k in range(n):
        img = base.copy()
        x = (7 * k) % (W - 20)
        img[10:30, x : x + 20] = 255
        out.append(simplejpeg.encode_jpeg(img, 80, "RGB", "420"))
    return out


# -- 1. session overhead ---------------------------------------------------------------------------
def session_wall(sim_s: float, mode: str) -> tuple[float, float, int]:
    """(session wall s, s spent inside DisplayHub.on_message, messages the hub heard)."""
    cfg = SystemConfig(session=SessionConfig(duration_s=sim_s))
    s = Session(cfg)
    server = client = None
    stop = threading.Event()
    inside = [0.0, 0]
    if mode != "alone":
        hub = DisplayHub()

        def timed(topic, msg) -> None:
            t0 = time.perf_counter()
            hub.on_message(topic, msg)
            inside[0] += time.perf_counter() - t0
            inside[1] += 1

        s.bus.subscribe_all(timed)
        if mode == "served":
            app = create_app(hub)
            server = ServerThread(app).start()

            def read() -> None:
                with connect(f"ws://127.0.0.1:{server.port}/ws?token={app.state.webguard.token}") as ws:
                    while not stop.is_set():
                        try:
                            ws.recv(timeout=0.5)
                        except TimeoutError:
                            pass

            client = threading.Thread(target=read, daemon=True)
            client.start()
    try:
        return s.run().wall_s, inside[0], inside[1]
    finally:
        stop.set()
        if client is not None:
            client.join(2.0)
        if server is not None:
            server.stop()


# -- 2. hub calls ----------------------------------------------------------------------------------
def hub_calls(n: int = 20000) -> dict[str, float]:
    hub = DisplayHub()
    jpeg = frames(1)[0]
    st = BaseState(0.0, int(BaseMode.SAFE), False, False, False, False, (False,) * 4, 0, 0, 15000, -300, 2000, 2696)
    msgs = [
        (keys.CAMERA_IMAGE, CameraFrame(0.0, W, H, jpeg=jpeg)),
        (keys.OPERATOR_COG, CenterOfGravity(0.0, 0.01, 0.02, 500.0)),
        (keys.BELT_PATTERN, BeltPattern(0.0, np.zeros(8, np.uint8))),
        (keys.BASE_STATE, st),
        (keys.BASE_ODOM, Odometry(0.0, 0, 0, 0, 0.1, 0.0)),
        (keys.EVENTS, Event(0.0, "x")),
        (keys.LIDAR_SCAN, None),  # a topic the display does not show
    ]
    t0 = time.perf_counter()
    for k in range(n):
        topic, m = msgs[k % len(msgs)]
        hub.on_message(topic, m)
    per_msg_us = (time.perf_counter() - t0) / n * 1e6
    m = 2000
    t0 = time.perf_counter()
    for _ in range(m):
        json.dumps(hub.status())
    status_us = (time.perf_counter() - t0) / m * 1e6
    return {"on_message_us": per_msg_us, "status_json_us": status_us}


# -- 3. frames to a client -------------------------------------------------------------------------
class Receiver(threading.Thread):
    """Collects (receive time, frame index) from a WebSocket in a thread."""

    def __init__(self, url: str, index_of, subprotocols=None, on_open=None) -> None:
        super().__init__(daemon=True)
        self.url, self.index_of, self.subprotocols, self.on_open = url, index_of, subprotocols, on_open
        self.got: list[tuple[float, int]] = []
        self.ready = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        with connect(self.url, subprotocols=self.subprotocols, max_size=None) as ws:
            if self.on_open is not None:
                self.on_open(ws)
            self.ready.set()
            while not self.stop.is_set():
                try:
                    m = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(m, bytes):
                    k = self.index_of(m)
                    if k is not None:
                        self.got.append((time.perf_counter(), k))


def drive(publish, fs: list[bytes], rate_hz: float | None, rx: Receiver) -> dict[str, float]:
    sent: dict[int, float] = {}
    t0 = time.perf_counter()
    for k, f in enumerate(fs):
        if rate_hz is not None:
            due = t0 + k / rate_hz
            while (d := due - time.perf_counter()) > 0:
                time.sleep(min(d, 0.005))
        sent[k] = time.perf_counter()
        publish(k, f)
    t_end = time.perf_counter()
    time.sleep(0.3)  # let the last frames arrive
    got = [(t, k) for t, k in rx.got if k in sent and t >= sent[k]]  # not a frame left from before
    lat = [(t - sent[k]) * 1000.0 for t, k in got]
    out = {"received": len(got), "sent": len(fs), "fps": len(got) / max(1e-9, t_end - t0)}
    if lat:
        lat.sort()
        out["p50_ms"] = statistics.median(lat)
        out["p95_ms"] = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
    return out


def ours(fs_paced: list[bytes], fs_burst: list[bytes]) -> tuple[dict, dict]:
    hub = DisplayHub()
    app = create_app(hub)
    server = ServerThread(app).start()
    results = []
    try:
        for fs, rate in ((fs_paced, 15.0), (fs_burst, 120.0)):
            index = {f: k for k, f in enumerate(fs)}
            rx = Receiver(f"ws://127.0.0.1:{server.port}/ws?token={app.state.webguard.token}", index.get)
            rx.start()
            rx.ready.wait(5)
            results.append(
                drive(lambda k, f: hub.on_message(keys.CAMERA_IMAGE, CameraFrame(k / 15.0, W, H, jpeg=f)), fs, rate, rx)
            )
            rx.stop.set()
            rx.join(2)
    finally:
        server.stop()
    return results[0], results[1]


def foxglove_peer(fs_paced: list[bytes], fs_burst: list[bytes]) -> tuple[dict, dict]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import foxglove
        from foxglove.channels import CompressedImageChannel
        from foxglove.messages import CompressedImage
    server = foxglove.start_server(host="127.0.0.1", port=0)
    channel = CompressedImageChannel("/camera/image")
    results = []

    def subscribe(ws) -> None:
        while True:
            m = json.loads(ws.recv(timeout=5))
            if m.get("op") == "advertise":
                cid = next(c["id"] for c in m["channels"] if c["topic"] == "/camera/image")
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]}))
                return

    def index_of(b: bytes) -> int | None:
        if len(b) < 13 or b[0] != 0x01:
            return None
        return int.from_bytes(b[5:13], "little")  # the log time we gave: the frame index

    try:
        for fs, rate in ((fs_paced, 15.0), (fs_burst, 120.0)):
            rx = Receiver(
                f"ws://127.0.0.1:{server.port}", index_of, subprotocols=["foxglove.sdk.v1"], on_open=subscribe
            )
            rx.start()
            rx.ready.wait(5)
            time.sleep(0.2)  # the subscription reaches the server
            results.append(
                drive(
                    lambda k, f: channel.log(CompressedImage(data=f, format="jpeg", frame_id="camera"), log_time=k),
                    fs,
                    rate,
                    rx,
                )
            )
            rx.stop.set()
            rx.join(2)
    finally:
        server.stop()
    return results[0], results[1]


# -- 4. frame to the screen in Chromium -----------------------------------------------------------
CHROMIUM = "/usr/bin/chromium"

# Which frame the page shows: the page makes an object URL of each frame's blob; the one shown when
# its <img> loads is the latest made. Frames are told apart by their size (a comment pads each).
INIT_JS = """
const _made = URL.createObjectURL;
URL.createObjectURL = (blob) => { window.lastSize = blob.size; return _made(blob); };
"""
SHOWN_JS = """() => {
  window.shown = [];
  const img = document.getElementById('camera');
  const now = () => performance.timeOrigin + performance.now();
  new MutationObserver(() => window.shown.push([window.lastSize, now()]))
    .observe(img, {attributes: true, attributeFilter: ['data-frames']});
}"""


def padded(jpeg: bytes, k: int) -> bytes:
    """``jpeg`` with a comment segment of ``k + 1`` bytes after SOI: the same picture, a unique size."""
    body = bytes(k + 1)
    return jpeg[:2] + b"\xff\xfe" + (len(body) + 2).to_bytes(2, "big") + body + jpeg[2:]


def to_screen(fs: list[bytes], rate_hz: float = 15.0) -> dict[str, float]:
    """Publish ``fs`` at ``rate_hz`` into a hub whose page is open in Chromium; publish -> shown."""
    from importlib import resources

    from playwright.sync_api import sync_playwright

    page_html = (resources.files("pacavatar.ui") / "static" / "index.html").read_text(encoding="utf-8")
    hub = DisplayHub()
    server = ServerThread(create_app(hub)).start()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox", "--disable-gpu"])
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.add_init_script(INIT_JS)
            page.goto(server.url)
            page.wait_for_function("() => document.getElementById('display-link').textContent === 'display: live'")
            hub.on_message(keys.CAMERA_IMAGE, CameraFrame(0.0, W, H, jpeg=fs[0]))  # warm the decoder
            page.wait_for_function("() => Number(document.getElementById('camera').dataset.frames || 0) >= 1")
            page.evaluate(SHOWN_JS)
            sent: list[float] = []
            t0 = time.perf_counter()
            for k, f in enumerate(fs):
                while (d := t0 + k / rate_hz - time.perf_counter()) > 0:
                    time.sleep(min(d, 0.005))
                sent.append(time.time() * 1000.0)
                hub.on_message(keys.CAMERA_IMAGE, CameraFrame((k + 1) / rate_hz, W, H, jpeg=f))
            time.sleep(0.5)
            shown = page.evaluate("() => window.shown")
            browser.close()
    finally:
        server.stop()
    index = {len(f): k for k, f in enumerate(fs)}
    lat = sorted(t_ms - sent[index[size]] for size, t_ms in shown if size in index)
    out = {"sent": len(fs), "shown": len(lat), "map_panel": 'id="map' in page_html}
    if lat:
        out["p50_ms"] = statistics.median(lat)
        out["p95_ms"] = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim-s", type=float, default=8.0, help="simulated seconds per session run")
    ap.add_argument("--frames", type=int, default=45, help="frames published at 15 Hz (and 4x that at 120 Hz)")
    ap.add_argument("--screen", action="store_true", help="4. also camera frame -> screen in Chromium")
    ap.add_argument("--only-screen", action="store_true", help="only part 4")
    args = ap.parse_args()
    if args.only_screen:
        return screen_part(args.frames * 4)

    print(f"1. session overhead ({args.sim_s:g} s simulated, default config, best of 3; the machine is shared, so")
    print("   the wall times carry noise; the time inside the hub is measured directly)")
    print(f"   {'run':34s} {'wall s':>7s} {'x real time':>12s} {'in hub ms':>10s} {'msgs':>6s} {'hub share':>10s}")
    for mode, label in (
        ("alone", "session alone"),
        ("hub", "session + DisplayHub"),
        ("served", "session + hub + server + 1 client"),
    ):
        wall, in_hub, n = min(session_wall(args.sim_s, mode) for _ in range(3))
        share = f"{100 * in_hub / wall:9.1f}%" if n else f"{'-':>10s}"
        print(f"   {label:34s} {wall:7.2f} {args.sim_s / wall:12.1f} {in_hub * 1000:10.1f} {n:6d} {share}")

    h = hub_calls()
    print("\n2. hub calls")
    print(f"   on_message (mix of 7 topics)   {h['on_message_us']:8.2f} us per message")
    print(f"   status() + json.dumps          {h['status_json_us']:8.1f} us per call")

    fs_paced = frames(args.frames)
    fs_burst = frames(4 * args.frames)
    print(
        f"\n3. camera frames ({W}x{H} JPEG, ~{np.mean([len(f) for f in fs_paced]) / 1024:.0f} KiB) "
        "to one WebSocket client on loopback"
    )
    print(
        f"   {'server':44s} {'15 Hz: got':>10s} {'p50 ms':>7s} {'p95 ms':>7s} "
        f"{'120 Hz: got':>11s} {'p50 ms':>7s} {'p95 ms':>7s}"
    )
    for name, fn in (
        ("pacavatar /ws (DisplayHub, FastAPI+uvicorn)", ours),
        ("foxglove-sdk start_server (CompressedImage)", foxglove_peer),
    ):
        paced, burst = fn(fs_paced, fs_burst)
        print(
            f"   {name:44s} {paced['received']:>4d}/{paced['sent']:<5d} "
            f"{paced.get('p50_ms', float('nan')):7.1f} {paced.get('p95_ms', float('nan')):7.1f}"
            f" {burst['received']:>5d}/{burst['sent']:<5d} "
            f"{burst.get('p50_ms', float('nan')):7.1f} {burst.get('p95_ms', float('nan')):7.1f}"
        )
    if args.screen:
        return screen_part(args.frames * 4)
    return 0


def screen_part(n: int) -> int:
    import os

    if not os.path.exists(CHROMIUM):
        print(f"\n4. camera frame to the screen: {CHROMIUM} is absent (scripts/ci_browser_setup.sh)")
        return 0
    r = to_screen([padded(frames(1)[0], k) for k in range(n)])
    print(f"\n4. camera frame to the screen: Chromium (headless) showing the display page, {n} frames at 15 Hz")
    print(f"   map panel on the page in this build: {'yes' if r['map_panel'] else 'no (not merged here)'}")
    print(f"   {'shown':>9s} {'p50 ms':>7s} {'p95 ms':>7s}")
    print(
        f"   {r['shown']:>4d}/{r['sent']:<4d} {r.get('p50_ms', float('nan')):7.1f} {r.get('p95_ms', float('nan')):7.1f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
