"""The display's map (issue 11 item 5): the SLAM map, the robot and its path, the perceptual GNG,
the attentional points and the waypoint plan, kept live for the page.

:class:`MapState` is the map part of ``DisplayHub`` (``ui/hub.py`` keeps one and feeds it the
topics in :data:`MAP_TOPICS` under its lock):

* ``slam/map`` (``SlamMap``, every ``map_period_s`` = 2 s from the robot): the occupancy grid;
* ``slam/pose`` (``Pose2D``, at the lidar's rate): the robot, and its path (a point every
  ``path_step_m``, the last ``max_path_points``);
* ``cognition/graph`` (``PerceptualGraph``, 1 Hz from the cognition node): GNG nodes, edges and
  the latest attentional points;
* ``operator/waypoint`` (a dict, on each change, ``act/waypoint.py``): mode, state, goal and path.

Everything is in the SLAM map's frame (a GNG learnt on the world's true map, ``frame_id`` =
``world``, is passed on with its frame and the page does not draw it over the SLAM map).

What the page gets (``install_map_routes``), and why in two parts: ``GET /api/map`` is JSON with
the vectors (pose, path, GNG, attention, plan, and the grid's metadata with its ``seq``), polled at
4 Hz and a few kB, drawn on a canvas; ``GET /api/map.png`` is the grid itself, one grey pixel per
cell (north up), encoded once per new map (every 2 s) and fetched by the page only when the
``seq`` changes. One server-rendered picture of it all would have to be re-encoded at the pose
rate for every viewer, and would need a plotting library on the display's machine; the report's
matplotlib figures (``record/report.py``) take about 100 ms each, too slow for a live view.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections import deque
from typing import Any, Protocol

import numpy as np
from fastapi import Request
from fastapi.responses import JSONResponse, Response

from pacavatar.bus import keys
from pacavatar.msgs import OccupancyGrid, PerceptualGraph, Pose2D, SlamMap

__all__ = ["MAP_TOPICS", "FloorToImage", "MapState", "grid_png", "install_map_routes", "path_in_image"]


class FloorToImage(Protocol):
    """What the camera view needs of the camera model (``perceive/camera_model.CameraModel``; the
    runner hands it in, ``ui`` imports no percept)."""

    forward_offset_m: float

    def ground_to_image(self, x_fwd_m: Any, y_left_m: Any) -> tuple[np.ndarray, np.ndarray]: ...


MAP_TOPICS = frozenset({keys.SLAM_MAP, keys.SLAM_POSE, keys.COGNITION_GRAPH, keys.OPERATOR_WAYPOINT})


def grid_png(grid: OccupancyGrid) -> bytes:
    """The occupancy grid as an 8-bit greyscale PNG, one pixel per cell, north (largest y) at the
    top: free white, occupied near black, in between by occupancy, unknown mid grey."""
    d = np.asarray(grid.data, dtype=np.int16)
    img = np.where(d < 0, 170, 255 - np.clip(d, 0, 100) * 225 // 100).astype(np.uint8)[::-1]
    h, w = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))  # filter type 0 per row

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)  # 8-bit greyscale, no interlace
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def path_in_image(
    path_xy: np.ndarray, pose: tuple[float, float, float], camera: FloorToImage, step_m: float = 0.05
) -> list[list[float]]:
    """A map-frame path as seen in the camera image: normalised ``[u, v]`` points (0..1 from the
    top-left), the path densified every ``step_m`` so its image is a fair polyline, only the floor
    in front of the camera (and not beyond 4 m) kept."""
    p = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return []
    pts = [p[0]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / step_m)))
        pts += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    q = np.array(pts)
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    dx, dy = q[:, 0] - x, q[:, 1] - y
    fwd, left = c * dx + s * dy, -s * dx + c * dy
    keep = (fwd > camera.forward_offset_m + 0.05) & (np.hypot(fwd, left) < 4.0)
    if not keep.any():
        return []
    u, v = camera.ground_to_image(fwd[keep], left[keep])
    ok = np.isfinite(u) & np.isfinite(v) & (u > -0.5) & (u < 1.5) & (v > -0.5) & (v < 1.5)
    return [[round(float(a), 4), round(float(b), 4)] for a, b in zip(u[ok], v[ok])]


class MapState:
    """The latest map, pose, path, GNG and plan (not thread-safe: the hub holds its lock)."""

    def __init__(self, path_step_m: float = 0.05, max_path_points: int = 4000, camera: FloorToImage | None = None):
        self.path_step_m = path_step_m
        self.camera = camera  # None: the planned path is not drawn into the camera view
        self._grid: OccupancyGrid | None = None
        self._grid_t = 0.0
        self.grid_seq = 0
        self._png: tuple[int, bytes] | None = None
        self._pose: Pose2D | None = None
        self._path: deque[tuple[float, float]] = deque(maxlen=max_path_points)
        self._graph: PerceptualGraph | None = None
        self._plan: dict[str, Any] | None = None
        self.seq = 0  # changes with anything here
        self.ignored = 0

    def on_message(self, topic: str, msg: Any) -> float | None:
        """Take one message of :data:`MAP_TOPICS`; its stamp, or None when it was not usable."""
        if topic == keys.SLAM_MAP and isinstance(msg, SlamMap):
            self._grid, self._grid_t = msg.grid, msg.t_s
            self.grid_seq += 1
        elif topic == keys.SLAM_POSE and isinstance(msg, Pose2D):
            self._pose = msg
            last = self._path[-1] if self._path else None
            if last is None or math.hypot(msg.x_m - last[0], msg.y_m - last[1]) >= self.path_step_m:
                self._path.append((float(msg.x_m), float(msg.y_m)))
        elif topic == keys.COGNITION_GRAPH and isinstance(msg, PerceptualGraph):
            self._graph = msg
        elif topic == keys.OPERATOR_WAYPOINT and isinstance(msg, dict) and isinstance(msg.get("state"), str):
            self._plan = dict(msg)
        else:
            self.ignored += 1
            return None
        self.seq += 1
        t = msg["t_s"] if isinstance(msg, dict) else msg.t_s
        return float(t) if isinstance(t, (int, float)) else None

    def png(self) -> tuple[int, bytes] | None:
        """``(grid_seq, PNG bytes)`` of the latest grid (encoded once per grid), None before one."""
        if self._grid is None:
            return None
        if self._png is None or self._png[0] != self.grid_seq:
            self._png = (self.grid_seq, grid_png(self._grid))
        return self._png

    def waypoint(self) -> dict[str, Any]:
        """The waypoint mode for the status: mode, state, detail, and the planned path as seen in
        the camera image from the robot's current pose (``path_image``)."""
        p = self._plan
        if p is None:
            return {"mode": "lean", "state": "idle", "detail": "", "goal": None, "path_image": []}
        img: list[list[float]] = []
        if p.get("state") == "following" and self._pose is not None and p.get("path") and self.camera is not None:
            pose = (self._pose.x_m, self._pose.y_m, self._pose.theta_rad)
            img = path_in_image(np.asarray(p["path"], dtype=np.float64), pose, self.camera)
        return {
            "mode": p.get("mode", "lean"),
            "state": p.get("state"),
            "detail": p.get("detail", ""),
            "goal": p.get("goal"),
            "path_image": img,
        }

    def snapshot(self) -> dict[str, Any]:
        """Everything the map panel draws, JSON-ready (map metres, the SLAM map's frame)."""
        g = self._grid
        grid = None
        if g is not None:
            h, w = g.shape
            grid = {
                "seq": self.grid_seq,
                "t_s": self._grid_t,
                "width": w,
                "height": h,
                "resolution_m": float(g.resolution_m),
                "origin_xy": [float(g.origin_xy[0]), float(g.origin_xy[1])],
            }
        pose = self._pose
        gr = self._graph
        plan = self._plan or {}
        return {
            "seq": self.seq,
            "grid": grid,
            "pose": None
            if pose is None
            else {"t_s": pose.t_s, "x_m": pose.x_m, "y_m": pose.y_m, "theta_rad": pose.theta_rad},
            "path": [[round(x, 3), round(y, 3)] for x, y in self._path],
            "gng": None
            if gr is None
            else {
                "t_s": gr.t_s,
                "frame_id": gr.frame_id,
                "nodes": np.round(gr.nodes, 3).tolist(),
                "edges": np.asarray(gr.edges, dtype=np.int64).tolist(),
            },
            "attention": [] if gr is None else np.round(gr.attention, 3).tolist(),
            "waypoint": {
                "mode": plan.get("mode", "lean"),
                "state": plan.get("state", "idle"),
                "goal": plan.get("goal"),
                "path": plan.get("path", []) if plan.get("state") == "following" else [],
                "via": plan.get("via", ""),
                "detail": plan.get("detail", ""),
            },
        }


def install_map_routes(app: Any, hub: Any, max_body_bytes: int) -> None:
    """``GET /api/map``, ``GET /api/map.png``, ``POST /api/mode`` (``{"mode": "lean"|"waypoint"}``)
    and ``POST /api/waypoint`` (``{"u": number, "v": number}``, normalised camera image
    coordinates 0..1) on the display's app (``ui/server.py`` calls this in ``create_app``)."""
    from pacavatar.ui.server import BadRequest, _parse_json_object, _read_body

    @app.get("/api/map")
    async def map_json() -> dict[str, Any]:
        snap: dict[str, Any] = hub.map_snapshot()
        return snap

    @app.get("/api/map.png")
    async def map_png() -> Response:
        p = hub.map_png()
        if p is None:
            raise BadRequest(404, "no map yet")
        seq, data = p
        headers = {"Cache-Control": "no-store", "X-Map-Seq": str(seq)}
        return Response(content=data, media_type="image/png", headers=headers)

    @app.post("/api/mode")
    async def mode(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, max_body_bytes), max_body_bytes, required=True)
        m = obj.get("mode")
        if m not in ("lean", "waypoint"):
            raise BadRequest(422, "'mode' must be 'lean' or 'waypoint'")
        if not hub.request_mode(m):
            return JSONResponse({"ok": False, "error": "the mode request was not delivered"}, status_code=503)
        return JSONResponse({"ok": True, "request": "mode", "mode": m})

    @app.post("/api/waypoint")
    async def waypoint(request: Request) -> JSONResponse:
        obj = _parse_json_object(await _read_body(request, max_body_bytes), max_body_bytes, required=True)
        uv = []
        for name in ("u", "v"):
            x = obj.get(name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= float(x) <= 1.0:
                raise BadRequest(422, f"'{name}' must be a number in 0..1 (normalised camera image coordinates)")
            uv.append(float(x))
        if not hub.request_waypoint(uv[0], uv[1]):
            return JSONResponse({"ok": False, "error": "the waypoint request was not delivered"}, status_code=503)
        return JSONResponse({"ok": True, "request": "waypoint", "u": uv[0], "v": uv[1]})
