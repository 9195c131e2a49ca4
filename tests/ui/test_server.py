"""The display server through FastAPI's TestClient: shapes, callbacks, frames, bad requests."""

import json
import time

import numpy as np
import pytest
import simplejpeg
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pacavatar.bus import keys
from pacavatar.msgs import CameraFrame, CenterOfGravity, Event, GazeSample
from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.server import DisplayServerConfig, create_app
from pacavatar.ui.webguard import WebGuard


def page_client(hub: DisplayHub, config: DisplayServerConfig | None = None) -> TestClient:
    """A client that behaves as the served page: its origin, JSON, the token (``ws_url`` for /ws)."""
    guard = WebGuard("testserver", 80)
    client = TestClient(
        create_app(hub, config, guard),
        headers={"origin": "http://testserver", "content-type": "application/json", "x-pacavatar-token": guard.token},
    )
    client.ws_url = f"/ws?token={guard.token}"  # type: ignore[attr-defined]
    return client


def jpeg(value: int) -> bytes:
    return simplejpeg.encode_jpeg(np.full((24, 32, 3), value, np.uint8), 90, "RGB")


class Calls:
    def __init__(self) -> None:
        self.arm: list[str] = []
        self.stop: list[str] = []
        self.gaze: list[tuple[float, float]] = []


@pytest.fixture
def setup():
    calls = Calls()
    hub = DisplayHub(on_arm=calls.arm.append, on_stop=calls.stop.append, on_gaze=lambda x, y: calls.gaze.append((x, y)))
    client = page_client(hub)
    return hub, client, calls


def test_page_and_its_files_are_served_locally(setup):
    _, client, _ = setup
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    for ref in ("/static/app.js", "/static/style.css"):
        assert ref in page.text
        r = client.get(ref)
        assert r.status_code == 200 and len(r.content) > 500
    assert "http://" not in page.text and "https://" not in page.text  # no CDN
    assert "//cdn" not in client.get("/static/app.js").text


def test_status_shape(setup):
    hub, client, _ = setup
    hub.on_message(keys.OPERATOR_COG, CenterOfGravity(t_s=1.5, x_m=0.01, y_m=0.0, total_load=2.0))
    hub.on_message(keys.EVENTS, Event(t_s=1.5, kind="operator.phase", detail="neutral"))
    hub.set_link("connected", 23.0)
    s = client.get("/api/status").json()
    for key in (
        "t_s",
        "camera",
        "cog",
        "belt",
        "motion",
        "base",
        "safety",
        "phase",
        "link",
        "gaze",
        "events",
        "session",
        "requests",
        "errors",
    ):
        assert key in s, key
    assert s["t_s"] == 1.5
    assert s["phase"]["instruction"] == "Sit relaxed"
    assert s["link"]["state"] == "connected" and s["link"]["rtt_ms"] == 23.0
    assert s["safety"]["armed"] is False


def test_frame_endpoint_returns_the_latest_jpeg(setup):
    hub, client, _ = setup
    r = client.get("/api/frame.jpg")
    assert r.status_code == 404 and r.json()["error"] == "no camera frame yet"
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=0.0, width=32, height=24, jpeg=jpeg(10)))
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=0.1, width=32, height=24, jpeg=jpeg(200)))
    r = client.get("/api/frame.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.content == jpeg(200) and r.headers["x-frame-seq"] == "2"
    img = simplejpeg.decode_jpeg(r.content, colorspace="RGB")
    assert img.shape == (24, 32, 3) and abs(int(img.mean()) - 200) <= 2


def test_arm_and_stop_fire_the_callbacks(setup):
    _, client, calls = setup
    assert client.post("/api/arm").json() == {"ok": True, "request": "arm"}
    assert client.post("/api/arm", json={"source": "clinician"}).status_code == 200
    r = client.post("/api/stop", json={"reason": "patient tired"})
    assert r.status_code == 200 and r.json()["ok"] is True
    assert calls.arm == ["display", "clinician"]
    assert calls.stop == ["patient tired"]


def test_stop_goes_through_even_with_a_bad_body(setup):
    hub, client, calls = setup
    r = client.post("/api/stop", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 200
    assert r.json()["ok"] is True and "body ignored" in r.json()["warning"]
    assert calls.stop == ["stop pressed on the display"]
    assert hub.status()["errors"]["bad_requests_by_endpoint"] == {"/api/stop": 1}


def test_undelivered_requests_say_so():
    client = page_client(DisplayHub())  # no callbacks connected
    r = client.post("/api/stop")
    assert r.status_code == 503 and r.json()["ok"] is False and "by hand" in r.json()["error"]
    assert client.post("/api/arm").status_code == 503


def test_gaze_points_reach_the_callback(setup):
    _, client, calls = setup
    assert client.post("/api/gaze", json={"x": 0.25, "y": 0.5}).json() == {"ok": True}
    assert client.post("/api/gaze", json={"x": 1, "y": -0.1}).status_code == 200  # gaze may leave the view
    assert calls.gaze == [(0.25, 0.5), (1.0, -0.1)]


@pytest.mark.parametrize(
    ("path", "body", "status", "words"),
    [
        ("/api/gaze", b"", 400, "required"),
        ("/api/gaze", b'{"x": 0.1,', 400, "not valid JSON"),
        ("/api/gaze", b"[0.1, 0.2]", 422, "JSON object"),
        ("/api/gaze", b'{"x": 0.1}', 422, "'y' is missing"),
        ("/api/gaze", b'{"x": "left", "y": 0.2}', 422, "must be a number"),
        ("/api/gaze", b'{"x": true, "y": 0.2}', 422, "must be a number"),
        ("/api/gaze", b'{"x": NaN, "y": 0.2}', 400, "not valid JSON"),
        ("/api/gaze", b'{"x": 1e308, "y": 0.2}', 422, "outside"),
        ("/api/gaze", b"\xff\xfe", 400, "not valid JSON"),
        ("/api/arm", b'{"source": 5}', 422, "must be a string"),
        ("/api/arm", b"{bad", 400, "not valid JSON"),
        ("/api/arm", b"x" * 5000, 413, "larger than"),
    ],
)
def test_malformed_requests_get_a_clear_4xx_and_are_counted(setup, path, body, status, words):
    hub, client, calls = setup
    r = client.post(path, content=body, headers={"content-type": "application/json"})
    assert r.status_code == status
    j = r.json()
    assert words in j["error"] and j["status"] == status
    assert calls.arm == [] and calls.gaze == []
    assert hub.status()["errors"]["bad_requests_by_endpoint"] == {path: 1}


def test_unknown_paths_and_methods_are_json_errors(setup):
    hub, client, _ = setup
    assert client.get("/api/nothing").json() == {"error": "Not Found", "status": 404}
    assert client.get("/api/arm").status_code == 405
    assert hub.status()["errors"]["bad_requests"] == 2


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.binary(max_size=300))
def test_random_bodies_never_crash_the_server(setup, body):
    hub, client, calls = setup
    before = hub.status()["errors"]["bad_requests"] + len(calls.gaze)
    r = client.post("/api/gaze", content=body)
    assert r.status_code in (200, 400, 413, 422)
    assert hub.status()["errors"]["bad_requests"] + len(calls.gaze) == before + 1  # counted or delivered
    assert client.get("/api/status").status_code == 200


def test_websocket_pushes_status_frames_gaze_and_takes_mouse_points(setup):
    hub, client, calls = setup
    hub.on_message(keys.CAMERA_IMAGE, CameraFrame(t_s=0.0, width=32, height=24, jpeg=jpeg(77)))
    hub.on_message(keys.OPERATOR_GAZE, GazeSample(t_s=0.0, x=0.4, y=0.6))
    with client.websocket_connect(client.ws_url) as ws:
        got = {"status": None, "frame": None, "gaze": None}
        for _ in range(10):
            msg = ws.receive()
            if msg.get("bytes") is not None:
                got["frame"] = msg["bytes"]
            elif msg.get("text") is not None:
                j = json.loads(msg["text"])
                got[j["type"]] = j
            if all(v is not None for v in got.values()):
                break
        assert got["frame"] == jpeg(77)
        assert got["status"]["camera"]["seq"] == 1
        assert got["gaze"]["x"] == 0.4 and got["gaze"]["y"] == 0.6
        ws.send_text(json.dumps({"type": "gaze", "x": 0.1, "y": 0.9}))
        ws.send_text("not json")
        ws.send_text(json.dumps({"type": "hello"}))
        ws.send_bytes(b"\x00\x01")
        ws.send_text(json.dumps({"type": "gaze", "x": 0.2, "y": 0.8}))
        # the pushes go on; the gaze points arrive in order
        for _ in range(200):
            ws.receive()
            if len(calls.gaze) >= 2:
                break
    assert calls.gaze == [(0.1, 0.9), (0.2, 0.8)]
    assert hub.status()["errors"]["bad_requests_by_endpoint"] == {"/ws": 3}


def test_server_config_is_checked():
    with pytest.raises(ValueError):
        DisplayServerConfig(status_rate_hz=0)
    with pytest.raises(ValueError):
        DisplayServerConfig(status_rate_hz=1000)


@pytest.mark.realtime  # a 0.5 s bound on the trailing push: alone under pytest -n
def test_websocket_gaze_pushes_are_rate_limited_but_the_newest_arrives():
    hub = DisplayHub()
    rate = 20.0
    client = page_client(hub, DisplayServerConfig(gaze_push_rate_hz=rate))
    with client.websocket_connect(client.ws_url) as ws:
        ws.receive()  # the first status: the loop runs
        t0 = time.monotonic()
        for k in range(200):  # 200 samples at about 400 Hz, far above any tracker's rate
            hub.on_message(keys.OPERATOR_GAZE, GazeSample(t_s=k * 1e-4, x=k / 200, y=0.5))
            time.sleep(0.0025)  # pacing the producer
        t1 = time.monotonic()
        gazes = []
        while not gazes or gazes[-1]["x"] != 199 / 200:
            msg = ws.receive()
            if msg.get("text") is not None and json.loads(msg["text"])["type"] == "gaze":
                gazes.append(json.loads(msg["text"]))
            assert time.monotonic() - t0 < 5.0, "the newest gaze point never came"
        t2 = time.monotonic()
    assert len(gazes) <= (t2 - t0) * rate + 2, f"{len(gazes)} gaze pushes in {t2 - t0:.2f} s"
    assert t2 - t1 < 0.5  # the trailing point came within a few push periods


def test_a_huge_streamed_body_is_refused_without_buffering_it(setup):
    hub, client, calls = setup

    def chunks():
        for _ in range(1000):
            yield b"x" * 1024  # 1 MiB, no content-length: the server must stop reading early

    r = client.post("/api/gaze", content=chunks())
    assert r.status_code == 413 and "larger than" in r.json()["error"]
    r = client.post("/api/stop", content=chunks())
    assert r.status_code == 200 and "body ignored" in r.json()["warning"] and len(calls.stop) == 1


def test_the_page_carries_this_runs_token(setup):
    _, client, _ = setup
    page = client.get("/")
    token = client.headers["x-pacavatar-token"]
    assert f'<meta name="pacavatar-token" content="{token}">' in page.text
    assert page.headers["cache-control"] == "no-store"
    other = TestClient(create_app(DisplayHub(), guard=WebGuard("testserver", 80))).get("/")
    assert token not in other.text  # a new run, a new token


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({"origin": "http://evil.example"}, 403),  # a cross-origin page
        ({"x-pacavatar-token": "0" * 43}, 403),  # a page of another run, or a guess
        ({"content-type": "text/plain"}, 415),  # a "simple" cross-site POST
        ({"host": "evil.example"}, 403),  # DNS rebinding
    ],
    ids=["cross-origin", "wrong-token", "text-plain", "foreign-host"],
)
def test_arm_stop_and_takeover_from_anywhere_but_the_page_are_refused_and_counted(setup, headers, status):
    hub, client, calls = setup
    taken: list[str] = []
    hub.connect_takeover(taken.append)
    for path in ("/api/arm", "/api/stop", "/api/takeover", "/api/gaze"):
        r = client.post(path, content=b'{"x": 0.5, "y": 0.5}', headers=headers)
        assert r.status_code == status, path
    assert calls.arm == [] and calls.stop == [] and calls.gaze == [] and taken == []
    assert hub.status()["errors"]["bad_requests"] == 4


def test_the_websocket_refuses_a_foreign_origin_host_or_missing_token(setup):
    from starlette.websockets import WebSocketDisconnect

    hub, client, _ = setup
    for url, headers in [
        ("/ws", {}),
        (client.ws_url, {"origin": "http://evil.example"}),
        (client.ws_url, {"host": "evil.example"}),
    ]:
        with pytest.raises(WebSocketDisconnect), client.websocket_connect(url, headers=headers) as ws:
            ws.receive()
    assert hub.status()["errors"]["bad_requests_by_endpoint"] == {"/ws": 3}


def test_takeover_reaches_its_callback_and_the_holder_is_shown(setup):
    hub, client, _ = setup
    taken: list[str] = []
    assert client.post("/api/takeover").status_code == 503  # nobody listens yet
    hub.connect_takeover(taken.append)
    assert client.post("/api/takeover", json={"source": "clinician"}).json() == {"ok": True, "request": "takeover"}
    assert taken == ["clinician"]
    hub.set_control("alice@pc1", mine=False, me="bob@pc2", expires_in_s=1.5, refused=3)
    c = client.get("/api/status").json()["control"]
    assert c == {"holder": "alice@pc1", "mine": False, "me": "bob@pc2", "expires_in_s": 1.5, "refused": 3}


def test_target_clicks_reach_the_hub_and_bad_ones_are_refused(setup):
    hub, client, calls = setup
    modes: list[str] = []
    hub.connect_requests(on_mode=modes.append)
    r = client.post("/api/target", json={"name": "stop"})
    assert r.status_code == 200 and r.json()["ok"] is True
    assert calls.stop == ["STOP by click on the display"]
    assert client.post("/api/target", json={"name": "mode"}).status_code == 200
    assert modes == ["waypoint"]
    assert client.post("/api/target", json={"name": "next"}).status_code == 409  # not calibrating
    assert client.post("/api/target", json={"name": "warp"}).status_code == 404
    assert client.post("/api/target", json={"name": 3}).status_code == 422
    assert client.post("/api/target", json={"name": "floor", "x": "left", "y": 0.5}).status_code == 422
    assert client.post("/api/target", content=b"").status_code == 400
    assert hub.status()["errors"]["bad_requests_by_endpoint"]["/api/target"] == 4
    assert [e.kind for e in hub.take_events()] == ["ui.click", "ui.click"]
