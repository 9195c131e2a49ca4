"""The display server: a FastAPI app over a ``DisplayHub``, and a way to run it in a thread.

Endpoints (all JSON unless said otherwise):

* ``GET /`` the page (``static/index.html``; ``/static/app.js``, ``/static/style.css``, all local,
  no build step, no CDN);
* ``GET /api/status`` the hub's snapshot (``DisplayHub.status()``);
* ``GET /api/frame.jpg`` the latest camera frame (``image/jpeg``; 404 before the first one);
* ``POST /api/arm`` body optional ``{"source": str}``: asks the robot to arm (``on_arm``);
* ``POST /api/stop`` body optional ``{"reason": str}``: asks the robot to stop (``on_stop``). STOP
  always goes through: a malformed body is counted and reported in the answer, but the stop is
  still requested;
* ``POST /api/takeover`` body optional ``{"source": str}``: the clinician takes control of the robot
  from whichever operator holds its lease (``on_takeover``; ``status()["control"]`` says who holds it);
* ``POST /api/gaze`` body ``{"x": number, "y": number}``, normalised to the whole page (the display,
  as an eye tracker's gaze: (0, 0) top-left, (1, 1) bottom-right, finite, within -1..2): a pointer
  point for ``on_gaze``;
* ``POST /api/target`` body ``{"name": str[, "x": number, "y": number]}``: the clinician clicked a
  dwell target of the layout (``status()["dwell"]["layout"]``; ``floor`` at display point x, y):
  the same as a dwell on it (404 for an unknown target, 409 if it is not live now);
* ``GET /api/map``, ``GET /api/map.png``, ``POST /api/mode``, ``POST /api/waypoint``: the map panel
  and the waypoint mode (``ui/mapview.py``);
* ``WebSocket /ws``: the server pushes the status as text (JSON ``{"type": "status", ...}``) at
  ``status_rate_hz``, each new camera frame once as a binary message (the JPEG bytes), and new gaze
  points as ``{"type": "gaze", ...}``; the page sends mouse points as ``{"type": "gaze", "x", "y"}``.

A malformed request (not JSON, not an object, a missing or wrong field, a body too large, an unknown
path) gets a 4xx answer ``{"error": "...", "status": code}`` and is counted in the hub
(``status()["errors"]``); nothing a client sends can stop the server.

Every request and the WebSocket pass ``ui/webguard.py`` first: Host must name this server; POSTs
need the page's own Origin, ``Content-Type: application/json`` and the per-run token
(``X-Pacavatar-Token``), which the page receives in ``<meta name="pacavatar-token">`` when served;
the WebSocket needs ``?token=``. A refusal (403/415) is counted like a malformed request. The
page's STOP goes through the same checks: only this page can stop (or arm) the robot from here.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass
from importlib import resources
from typing import Any

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.webguard import WebGuard

__all__ = ["DisplayServerConfig", "ServerThread", "create_app", "parse_gaze"]

log = logging.getLogger(__name__)

GAZE_MIN, GAZE_MAX = -1.0, 2.0  # gaze may fall outside the view (gaze.md), but not absurdly far


@dataclass(frozen=True, slots=True)
class DisplayServerConfig:
    status_rate_hz: float = 10.0  # status pushes on the WebSocket (frames go at once)
    gaze_push_rate_hz: float = 30.0  # gaze marker updates at most this often (trackers give 90 Hz)
    max_body_bytes: int = 4096  # larger request bodies are refused (413)
    max_text_chars: int = 200  # longest "source" / "reason" string taken

    def __post_init__(self) -> None:
        if not 0 < self.status_rate_hz <= 100:
            raise ValueError(f"status_rate_hz must be in (0, 100], got {self.status_rate_hz}")
        if not 0 < self.gaze_push_rate_hz <= 1000:
            raise ValueError(f"gaze_push_rate_hz must be in (0, 1000], got {self.gaze_push_rate_hz}")


class BadRequest(Exception):
    """A request the server refuses, with the HTTP status and a message for the client."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def _parse_json_object(body: bytes, max_bytes: int, required: bool) -> dict[str, Any]:
    """The body as a JSON object; an empty body is ``{}`` unless ``required``."""
    if len(body) > max_bytes:
        raise BadRequest(413, f"body of {len(body)} bytes is larger than {max_bytes}")
    if not body.strip():
        if required:
            raise BadRequest(400, "a JSON object body is required")
        return {}
    try:
        obj = json.loads(body, parse_constant=_reject_constant)
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadRequest(400, f"body is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise BadRequest(422, f"body must be a JSON object, got {type(obj).__name__}")
    return obj


async def _read_body(request: Request, max_bytes: int) -> bytes:
    """The body, read only up to ``max_bytes`` (a larger one is refused, not buffered)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        raise BadRequest(413, f"body of {declared} bytes is larger than {max_bytes}")
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > max_bytes:
            raise BadRequest(413, f"body is larger than {max_bytes} bytes")
    return bytes(body)


def _text_field(obj: dict[str, Any], name: str, default: str, max_chars: int) -> str:
    v = obj.get(name, default)
    if not isinstance(v, str):
        raise BadRequest(422, f"'{name}' must be a string")
    return v[:max_chars]


def parse_gaze(obj: Any) -> tuple[float, float]:
    """``{"x": number, "y": number}`` -> (x, y), or BadRequest(422) saying what is wrong."""
    if not isinstance(obj, dict):
        raise BadRequest(422, "gaze must be a JSON object with numbers 'x' and 'y'")
    out = []
    for name in ("x", "y"):
        if name not in obj:
            raise BadRequest(422, f"gaze field '{name}' is missing")
        v = obj[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise BadRequest(422, f"gaze field '{name}' must be a number, got {type(v).__name__}")
        v = float(v)
        if not math.isfinite(v) or not GAZE_MIN <= v <= GAZE_MAX:
            raise BadRequest(422, f"gaze field '{name}' = {v} is outside {GAZE_MIN}..{GAZE_MAX}")
        out.append(v)
    return out[0], out[1]


def _static_dir() -> str:
    return str(resources.files("pacavatar.ui") / "static")


def create_app(hub: DisplayHub, config: DisplayServerConfig | None = None, guard: WebGuard | None = None) -> FastAPI:
    """The display's web app over ``hub``, behind ``guard`` (by default a new one, with a new token,
    that ``ServerThread`` binds to its address). Serve it with uvicorn (``ServerThread``) or test it
    with ``fastapi.testclient.TestClient`` and ``WebGuard("testserver", 80)``."""
    cfg = config or DisplayServerConfig()
    guard = guard if guard is not None else WebGuard()
    if guard.on_refused is None:
        guard.on_refused = lambda path, status, reason: hub.note_bad_request(path)
    app = FastAPI(title="pacavatar display", docs_url=None, redoc_url=None, openapi_url=None)
    guard.install(app)
    static = _static_dir()
    with open(f"{static}/index.html", encoding="utf-8") as f:
        page = f.read()
    app.mount("/static", StaticFiles(directory=static), name="static")

    def error(status: int, message: str, endpoint: str) -> JSONResponse:
        hub.note_bad_request(endpoint)
        log.info("display: %s %d %s", endpoint, status, message)
        return JSONResponse({"error": message, "status": status}, status_code=status)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error(exc.status_code, str(exc.detail), request.url.path)

    @app.exception_handler(BadRequest)
    async def _bad(request: Request, exc: BadRequest) -> JSONResponse:
        return error(exc.status, exc.message, request.url.path)

    @app.get("/", include_in_schema=False)
    async def index() -> HTMLResponse:
        return HTMLResponse(guard.inject(page), headers={"Cache-Control": "no-store", "X-Frame-Options": "DENY"})

    @app.get("/api/status")
    async def status() -> dict[str, Any]:
        return hub.status()

    @app.get("/api/frame.jpg")
    async def frame() -> Response:
        f = hub.frame()
        if f is None:
            raise BadRequest(404, "no camera frame yet")
        seq, jpeg = f
        return Response(
            content=jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store", "X-Frame-Seq": str(seq)}
        )

    @app.post("/api/arm")
    async def arm(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, cfg.max_body_bytes), cfg.max_body_bytes, required=False)
        source = _text_field(obj, "source", "display", cfg.max_text_chars)
        ok = hub.request_arm(source)
        if not ok:
            return JSONResponse(
                {"ok": False, "error": "the arm request was not delivered (no listener, or it failed)"}, status_code=503
            )
        return JSONResponse({"ok": True, "request": "arm"})

    @app.post("/api/stop")
    async def stop(request: Request) -> JSONResponse:
        # STOP first, questions after: a bad body never prevents the stop request.
        warning = None
        reason = "stop pressed on the display"
        try:
            obj = _parse_json_object(await _read_body(request, cfg.max_body_bytes), cfg.max_body_bytes, required=False)
            reason = _text_field(obj, "reason", reason, cfg.max_text_chars)
        except BadRequest as exc:
            hub.note_bad_request(request.url.path)
            warning = f"body ignored: {exc.message}"
        ok = hub.request_stop(reason)
        body: dict[str, Any] = {"ok": ok, "request": "stop"}
        if warning:
            body["warning"] = warning
        if not ok:
            body["error"] = "the stop request was not delivered (no listener, or it failed): stop the robot by hand"
            return JSONResponse(body, status_code=503)
        return JSONResponse(body)

    @app.post("/api/takeover")
    async def takeover(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, cfg.max_body_bytes), cfg.max_body_bytes, required=False)
        source = _text_field(obj, "source", "display", cfg.max_text_chars)
        if not hub.request_takeover(source):
            return JSONResponse(
                {"ok": False, "error": "the take-over request was not delivered (no listener, or it failed)"},
                status_code=503,
            )
        return JSONResponse({"ok": True, "request": "takeover"})

    # -- the display's dwell targets, clicked by the clinician (ui/dwell.py, DisplayHub.request_target)
    @app.post("/api/target")
    async def target(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, cfg.max_body_bytes), cfg.max_body_bytes, required=True)
        name = obj.get("name")
        if not isinstance(name, str) or not name:
            raise BadRequest(422, "'name' must be the name of a display target")
        x = y = None
        if "x" in obj or "y" in obj:
            x, y = parse_gaze(obj)
        try:
            ok = hub.request_target(name[: cfg.max_text_chars], x, y)
        except KeyError:
            raise BadRequest(404, f"no display target {name[: cfg.max_text_chars]!r}") from None
        except ValueError as exc:  # a floor point outside the camera view
            raise BadRequest(422, str(exc)) from None
        if not ok:
            return JSONResponse(
                {"ok": False, "error": f"{name} was not carried out (not live now, or no listener)"}, status_code=409
            )
        return JSONResponse({"ok": True, "request": "target", "name": name})

    # -- end of the dwell targets

    @app.post("/api/gaze")
    async def gaze(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, cfg.max_body_bytes), cfg.max_body_bytes, required=True)
        x, y = parse_gaze(obj)
        return JSONResponse({"ok": hub.push_gaze(x, y)})

    from pacavatar.ui.mapview import install_map_routes  # the map panel and the waypoint mode (mapnav)

    install_map_routes(app, hub, cfg.max_body_bytes)

    @app.websocket("/ws")
    async def ws(socket: WebSocket) -> None:
        await socket.accept()
        receiver = asyncio.create_task(_receive(socket, hub, cfg))
        try:
            await _send_loop(socket, hub, cfg, receiver)
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass  # the page went away (RuntimeError: send after close)
        finally:
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await receiver

    return app


async def _send_loop(socket: WebSocket, hub: DisplayHub, cfg: DisplayServerConfig, receiver: asyncio.Task) -> None:
    """Status every 1/status_rate_hz; each new frame as soon as the hub has it (the hub's update
    listener wakes this loop from the feeding thread); the newest gaze point at most
    ``gaze_push_rate_hz``. A slow page gets the newest frame when it is ready for one: frames in
    between are skipped, never queued."""
    loop = asyncio.get_running_loop()
    wake = asyncio.Event()

    def on_update() -> None:  # on the feeding thread
        with contextlib.suppress(RuntimeError):  # the loop is closing: nothing left to wake
            loop.call_soon_threadsafe(wake.set)

    remove = hub.add_update_listener(on_update)
    receiver.add_done_callback(lambda _t: wake.set())
    status_period = 1.0 / cfg.status_rate_hz
    gaze_period = 1.0 / cfg.gaze_push_rate_hz
    sent_frame = -1
    sent_gaze = -1
    next_status = loop.time()
    next_gaze = loop.time()
    try:
        while not receiver.done():
            wake.clear()  # before looking: an update from now on wakes the wait below
            now = loop.time()
            if now >= next_status:
                await socket.send_text(
                    json.dumps({"type": "status", **hub.status()}, allow_nan=False, default=_json_default)
                )
                next_status = now + status_period
            f = hub.frame()
            if f is not None and f[0] != sent_frame:
                sent_frame = f[0]
                await socket.send_bytes(f[1])
            wake_at = next_status
            if hub.gaze_seq != sent_gaze:
                if loop.time() >= next_gaze:
                    sent_gaze = hub.gaze_seq
                    next_gaze = loop.time() + gaze_period
                    g = hub.gaze()
                    if g is not None:
                        await socket.send_text(json.dumps({"type": "gaze", **g}))
                else:
                    wake_at = min(wake_at, next_gaze)  # a newer gaze point waits for its turn
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), max(0.0, wake_at - loop.time()))
    finally:
        remove()


def _json_default(o: Any) -> Any:
    return str(o)


async def _receive(socket: WebSocket, hub: DisplayHub, cfg: DisplayServerConfig) -> None:
    """Messages from the page: mouse gaze points. Bad ones are counted and dropped."""
    while True:
        msg = await socket.receive()
        if msg.get("type") == "websocket.disconnect":
            return
        text = msg.get("text")
        if text is None:
            hub.note_bad_request("/ws")
            continue
        try:
            obj = _parse_json_object(text.encode("utf-8", "replace"), cfg.max_body_bytes, required=True)
            if obj.get("type") != "gaze":
                raise BadRequest(422, "unknown message type")
            x, y = parse_gaze(obj)
        except BadRequest:
            hub.note_bad_request("/ws")
            continue
        hub.push_gaze(x, y)


class ServerThread:
    """Uvicorn serving an app on a background thread (for ``watch``, live runners and tests).

    ``start()`` waits until the socket listens (or raises after ``timeout_s``); ``port`` is the
    bound port (pass ``port=0`` for an ephemeral one); ``stop()`` shuts down and joins.
    """

    def __init__(self, app: FastAPI, host: str = "127.0.0.1", port: int = 0) -> None:
        import uvicorn

        # websockets' sans-I/O protocol: the legacy one is deprecated (warnings are errors here)
        self._config = uvicorn.Config(
            app, host=host, port=port, log_level="warning", ws="websockets-sansio", lifespan="off", access_log=False
        )
        self._server = uvicorn.Server(self._config)
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self._failure: BaseException | None = None
        self.host = host
        self.port = port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def start(self, timeout_s: float = 10.0) -> ServerThread:
        """Bind (here, so a port in use raises ``OSError`` in the caller) and serve in a thread."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.port))
        except OSError:
            sock.close()
            raise
        self.port = int(sock.getsockname()[1])
        self._sock = sock
        guard = getattr(getattr(self._config.app, "state", None), "webguard", None)
        if guard is not None:
            guard.bind(self.host, self.port)  # the page's own origin is known now (port 0: ephemeral)
        self._thread = threading.Thread(target=self._run, args=(sock,), name="display-server", daemon=True)
        self._thread.start()
        # Wait for the server's own flag (uvicorn sets ``started`` once it listens).
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive():
                self.stop()
                raise RuntimeError(f"the display server did not start on {self.host}:{self.port}: {self._failure}")
            if time.monotonic() > deadline:
                self.stop()
                raise TimeoutError(f"the display server did not start on {self.host}:{self.port} in {timeout_s} s")
            time.sleep(0.01)
        return self

    def _run(self, sock: socket.socket) -> None:
        try:
            self._server.run(sockets=[sock])
        except BaseException as exc:  # noqa: BLE001 - uvicorn ends with SystemExit when it cannot start
            self._failure = exc
            log.error("display server stopped: %r", exc)

    def stop(self, timeout_s: float = 5.0) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
