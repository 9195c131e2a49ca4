"""The display's map: the hub's map state, /api/map and /api/map.png, the mode and waypoint requests."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from tests.ui.test_server import page_client

from pacavatar.bus import keys
from pacavatar.msgs import OccupancyGrid, PerceptualGraph, Pose2D, SlamMap
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.ui.hub import DisplayHub
from pacavatar.ui.mapview import grid_png, path_in_image


def grid() -> OccupancyGrid:
    d = np.full((20, 30), -1, dtype=np.int8)
    d[2:18, 2:28] = 0
    d[2, 2:28] = 100
    return OccupancyGrid(d, 0.05, (-0.5, -0.25))


def feed(hub: DisplayHub) -> None:
    hub.on_message(keys.SLAM_MAP, SlamMap(1.0, grid()))
    for k in range(11):
        hub.on_message(keys.SLAM_POSE, Pose2D(1.0 + 0.1 * k, 0.02 * k, 0.0, 0.0))  # 2 cm steps
    nodes = np.array([[0.0, 0.1], [0.3, 0.1], [0.3, 0.4]])
    hub.on_message(
        keys.COGNITION_GRAPH,
        PerceptualGraph(2.0, "map", nodes, np.array([[0, 1], [1, 2]]), np.array([[0.5, 0.2]])),
    )
    plan = {"t_s": 2.1, "mode": "waypoint", "state": "following", "goal": [0.8, 0.0],
            "path": [[0.2, 0.0], [0.8, 0.0]], "via": "direct", "length_m": 0.6, "detail": ""}  # fmt: skip
    hub.on_message(keys.OPERATOR_WAYPOINT, plan)


def decode_png(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w = 8, b"", 0
    h = 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        tag, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        assert zlib.crc32(tag + body) & 0xFFFFFFFF == struct.unpack(">I", data[pos + 8 + n : pos + 12 + n])[0]
        if tag == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
            assert body[8:10] == b"\x08\x00"  # 8-bit greyscale
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, w + 1)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:]


def test_grid_png_is_the_grid_north_up() -> None:
    g = grid()
    img = decode_png(grid_png(g))
    assert img.shape == g.shape
    flipped = img[::-1]  # PNG row 0 is the top: the largest y
    assert (flipped[g.data < 0] == 170).all()
    assert (flipped[g.data == 0] == 255).all()
    assert (flipped[g.data == 100] == 30).all()


def test_hub_keeps_map_pose_path_gng_and_plan() -> None:
    hub = DisplayHub()
    assert hub.map_snapshot()["grid"] is None and hub.map_png() is None
    feed(hub)
    m = hub.map_snapshot()
    assert m["grid"] == {"seq": 1, "t_s": 1.0, "width": 30, "height": 20, "resolution_m": 0.05,
                         "origin_xy": [-0.5, -0.25]}  # fmt: skip
    assert m["pose"]["x_m"] == pytest.approx(0.2)
    assert m["path"] == [[0.0, 0.0], [0.06, 0.0], [0.12, 0.0], [0.18, 0.0]]  # kept once 5 cm from the last
    assert m["gng"]["frame_id"] == "map" and len(m["gng"]["nodes"]) == 3 and m["gng"]["edges"] == [[0, 1], [1, 2]]
    assert m["attention"] == [[0.5, 0.2]]
    assert m["waypoint"]["state"] == "following" and m["waypoint"]["path"] == [[0.2, 0.0], [0.8, 0.0]]
    # the status carries the plan as seen in the camera view (once the runner gave the camera
    # model): straight ahead, in the centre column
    assert hub.status()["waypoint"]["path_image"] == []
    hub.set_camera_model(CameraModel())
    w = hub.status()["waypoint"]
    assert w["mode"] == "waypoint" and len(w["path_image"]) > 5
    u = np.array(w["path_image"])
    assert np.allclose(u[:, 0], 0.5, atol=0.01) and (np.diff(u[:, 1]) < 0).all()  # farther = higher up
    seq, png = hub.map_png() or (0, b"")
    assert seq == 1 and hub.map_png() == (seq, png)  # encoded once per map
    hub.on_message(keys.SLAM_MAP, SlamMap(3.0, grid()))
    assert hub.map_png()[0] == 2  # type: ignore[index]
    # bad payloads on the map topics are counted, not kept
    hub.on_message(keys.SLAM_MAP, {"not": "a map"})
    hub.on_message(keys.OPERATOR_WAYPOINT, "nonsense")
    assert hub.status()["errors"]["ignored_messages"] == 2
    assert hub.map_snapshot()["grid"]["seq"] == 2


def test_path_in_image_round_trips_through_the_camera_model() -> None:
    cam = CameraModel()
    x, y = (float(a) for a in cam.image_to_ground(0.3, 0.6))
    pts = path_in_image(np.array([[1.0, 1.0], [1.0 + x, 1.0 + y]]), (1.0, 1.0, 0.0), cam)
    assert pts[-1] == pytest.approx([0.3, 0.6], abs=1e-3)
    assert path_in_image(np.array([[0.0, 0.0], [-1.0, 0.0]]), (0.0, 0.0, 0.0), cam) == []  # behind the robot


def test_map_endpoints_and_requests() -> None:
    modes: list[str] = []
    targets: list[tuple[float, float]] = []
    hub = DisplayHub()
    hub.connect_requests(on_mode=modes.append, on_waypoint=lambda u, v: targets.append((u, v)))
    client = page_client(hub)
    assert client.get("/api/map.png").status_code == 404
    feed(hub)
    r = client.get("/api/map")
    assert r.status_code == 200 and r.json()["grid"]["seq"] == 1 and len(r.json()["gng"]["nodes"]) == 3
    r = client.get("/api/map.png")
    assert r.headers["content-type"] == "image/png" and r.headers["x-map-seq"] == "1"
    assert decode_png(r.content).shape == (20, 30)
    assert client.post("/api/mode", json={"mode": "waypoint"}).json()["ok"]
    assert client.post("/api/waypoint", json={"u": 0.4, "v": 0.7}).json()["ok"]
    assert modes == ["waypoint"] and targets == [(0.4, 0.7)]
    for path, body in (
        ("/api/mode", {"mode": "fly"}),
        ("/api/mode", {}),
        ("/api/waypoint", {"u": 1.5, "v": 0.2}),
        ("/api/waypoint", {"u": "0.5", "v": 0.2}),
        ("/api/waypoint", {"u": True, "v": 0.2}),
    ):
        r = client.post(path, json=body)
        assert r.status_code == 422, (path, body)
    assert modes == ["waypoint"] and len(targets) == 1
    assert hub.status()["errors"]["bad_requests"] == 6  # and the 404 before the first map
    # no listener: the page is told
    assert page_client(DisplayHub()).post("/api/waypoint", json={"u": 0.4, "v": 0.7}).status_code == 503
