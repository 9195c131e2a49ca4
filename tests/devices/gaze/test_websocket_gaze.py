"""WebSocketGaze against a real websockets server on 127.0.0.1 (ephemeral port)."""

from __future__ import annotations

import json
import math
import queue
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from websockets.sync.server import serve

from _live import poll
from pacavatar.devices.base import DeviceTimeout
from pacavatar.devices.gaze.check import check_gaze
from pacavatar.devices.gaze.websocket import (
    BridgeGaze,
    BridgeReject,
    BridgeStatus,
    WebSocketGaze,
    WebSocketGazeConfig,
    parse_bridge_message,
)


class Bridge:
    """A stand-in for tobii-gaze-server: records what clients send, plays a script per client."""

    def __init__(self, script):
        self.script = script  # callable(ws, client_index)
        self.received: queue.Queue = queue.Queue()
        self.clients = 0
        self._server = serve(self._handler, "127.0.0.1", 0)
        self.port = self._server.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    @property
    def url(self):
        return f"ws://127.0.0.1:{self.port}"

    def _handler(self, ws):
        k = self.clients
        self.clients += 1
        self.received.put(json.loads(ws.recv(timeout=2.0)))
        self.script(ws, k)

    def close(self):
        self._server.shutdown()
        self._thread.join(timeout=3.0)


@pytest.fixture
def bridge_factory():
    made = []

    def make(script):
        b = Bridge(script)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def hold(ws):
    """Keep the connection open until the client goes away."""
    try:
        while True:
            ws.recv(timeout=5.0)
    except Exception:  # noqa: BLE001 - the bridge thread ends quietly however the connection ends
        pass


def cfg(bridge, **kw):
    return WebSocketGazeConfig(url=bridge.url, screen_width_px=1000, screen_height_px=500, **kw)


def test_sends_screen_size_and_normalises_pixels(bridge_factory):
    def script(ws, k):
        ws.send(json.dumps({"type": "status", "connected": True, "mode": "GAZE", "message": "tracking"}))
        for x, y in [(500, 250), (0, 0), (1000, 500), (1200, -50)]:
            ws.send(json.dumps({"type": "gaze", "x": x, "y": y}))
        hold(ws)

    b = bridge_factory(script)
    g = WebSocketGaze(cfg(b))
    g.connect()
    try:
        assert b.received.get(timeout=2) == {"action": "set_screen_size", "width": 1000, "height": 500}
        assert poll(lambda: g.stats()["samples"] == 4)
        got = g.read()
        assert [(s.x, s.y) for s in got] == [(0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (1.2, -0.1)]
        ts = [s.t_s for s in got]
        assert ts == sorted(ts) and all(math.isfinite(t) for t in ts)
        ev = g.events()
        assert [e.kind for e in ev] == ["gaze.connected", "gaze.status"]
        assert ev[1].data == {"connected": True, "mode": "GAZE"} and ev[1].detail == "tracking"
    finally:
        g.disconnect()


BAD = [
    "not json",
    "[1, 2]",
    '{"type": "gaze", "x": "a", "y": 1}',
    '{"type": "gaze", "x": 1}',
    '{"type": "gaze", "x": NaN, "y": 1}',
    '{"type": "gaze", "x": true, "y": 1}',
    '{"type": "wink"}',
    '{"type": "status", "connected": "yes"}',
    b"\x00\x01binary",
]


def test_malformed_messages_are_rejected_and_the_stream_goes_on(bridge_factory, caplog):
    def script(ws, k):
        for i, bad in enumerate(BAD):
            ws.send(bad)
            ws.send(json.dumps({"type": "gaze", "x": 100 * i, "y": 50}))
        hold(ws)

    b = bridge_factory(script)
    g = WebSocketGaze(cfg(b))
    g.connect()
    try:
        assert poll(lambda: g.stats()["messages"] == 2 * len(BAD))
        got = g.read()
        assert [s.x for s in got] == pytest.approx([0.1 * i for i in range(len(BAD))])
        st_ = g.stats()
        assert st_["rejected"] == len(BAD) and st_["samples"] == len(BAD)
        warned = [r for r in caplog.records if "rejected" in r.getMessage()]
        assert len(warned) == len(BAD)
        assert "not JSON" in warned[0].getMessage()
    finally:
        g.disconnect()


def test_reconnects_after_the_server_drops_the_connection(bridge_factory):
    def script(ws, k):
        ws.send(json.dumps({"type": "gaze", "x": 10 * (k + 1), "y": 10}))
        if k == 0:
            ws.close()  # the bridge restarts
        else:
            hold(ws)

    b = bridge_factory(script)
    g = WebSocketGaze(cfg(b, reconnect_backoff_ms=20))
    g.connect()
    try:
        assert poll(lambda: g.stats()["connects"] == 2)
        assert poll(lambda: g.stats()["samples"] == 2)
        assert [s.x for s in g.read()] == [0.01, 0.02]
        assert [e.kind for e in g.events()] == ["gaze.connected", "gaze.disconnected", "gaze.connected"]
        assert b.received.qsize() == 2  # the screen size is sent again on every connection
    finally:
        g.disconnect()


def test_no_server_times_out_with_a_clear_message(bridge_factory):
    b = bridge_factory(lambda ws, k: None)
    url = b.url
    b.close()  # nothing listens on the port any more
    g = WebSocketGaze(WebSocketGazeConfig(url=url, open_timeout_ms=300))
    with pytest.raises(DeviceTimeout, match="did not accept a WebSocket within 300 ms"):
        g.connect()


def test_conformance(bridge_factory):
    def script(ws, k):
        i = 0
        try:
            while True:
                ws.send(json.dumps({"type": "gaze", "x": 400 + i % 50, "y": 200}))
                i += 1
                time.sleep(1 / 60)
        except Exception:  # noqa: BLE001 - the bridge thread ends quietly however the connection ends
            pass

    b = bridge_factory(script)
    out = check_gaze(WebSocketGaze(cfg(b)), time.sleep, duration_s=0.5, min_samples=10)
    assert out["valid"] == out["samples"]


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_parser_never_raises(message):
    assert isinstance(parse_bridge_message(message), (BridgeGaze, BridgeStatus, BridgeReject))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=10),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=5), c, max_size=4),
    max_leaves=10,
)


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(["type", "x", "y", "connected", "mode", "message"]), json_values))
def test_parser_on_json_objects(obj):
    out = parse_bridge_message(json.dumps(obj))
    if isinstance(out, BridgeGaze):
        assert obj["type"] == "gaze"
        assert out.x_px == obj["x"] and out.y_px == obj["y"]
        assert math.isfinite(out.x_px) and math.isfinite(out.y_px)
    elif isinstance(out, BridgeStatus):
        assert obj["type"] == "status"


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.integers(0, 20))
def test_parser_round_trip_and_truncation(x, y, cut):
    text = json.dumps({"type": "gaze", "x": x, "y": y})
    assert parse_bridge_message(text) == BridgeGaze(x, y)
    if cut:
        assert isinstance(parse_bridge_message(text[:-cut]), BridgeReject)
