"""The recorder's per-topic writers record what the one-branch-per-stream sink of 544faeb recorded:
each message's bytes and log time (checked against a reference encoding built here the way that
sink built it, for every stream a simulated session records), and chunks cut at the same messages."""

from __future__ import annotations

import io
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import foxglove.messages as fm
import numpy as np
import orjson
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from pacavatar import msgs
from pacavatar.bus import keys, schemas
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.nodes.session import Session
from pacavatar.record.recorder import BATCH, McapRecorder

_OPTS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _stamp(t_s: float) -> fm.Timestamp:
    sec = math.floor(t_s)
    return fm.Timestamp(sec=int(sec), nsec=int(round((t_s - sec) * 1e9)) % 1_000_000_000)


def _pose(t_s: float, frame: str, x: float, y: float, th: float) -> fm.PoseInFrame:
    return fm.PoseInFrame(
        timestamp=_stamp(t_s),
        frame_id=frame,
        pose=fm.Pose(
            position=fm.Vector3(x=x, y=y, z=0.0),
            orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
        ),
    )


def _json(msg: Any) -> bytes:
    try:
        return orjson.dumps(msg, option=_OPTS)
    except TypeError:
        import json

        return json.dumps(schemas.encode(msg), separators=(",", ":")).encode()


def reference(topic: str, msg: Any) -> list[tuple[str, int, bytes]]:
    """(MCAP topic, log time, bytes) of what ``msg`` on ``topic`` is recorded as, built as 544faeb's
    ``McapRecorder.on_message`` built it (its Foxglove messages encoded by the SDK)."""
    ns = (
        _ns(msg["t_s"] if isinstance(msg, dict) else msg.t_s)
        if isinstance(msg, dict) and "t_s" in msg or hasattr(msg, "t_s")
        else 0
    )
    t = keys.mcap_topic
    if topic == keys.LIDAR_SCAN and isinstance(msg, msgs.LaserScan):
        n = len(msg.ranges_m)
        scan = fm.LaserScan(
            timestamp=_stamp(msg.t_s),
            frame_id="lidar",
            start_angle=msg.angle_min_rad,
            end_angle=msg.angle_min_rad + msg.angle_increment_rad * max(0, n - 1),
            ranges=np.asarray(msg.ranges_m, dtype=np.float64).tolist(),
            intensities=[] if msg.intensities is None else np.asarray(msg.intensities, dtype=np.float64).tolist(),
        )
        return [(t(topic), ns, scan.encode())]
    if topic == keys.CAMERA_IMAGE and isinstance(msg, msgs.CameraFrame):
        if msg.jpeg is None:
            return []
        img = fm.CompressedImage(timestamp=_stamp(msg.t_s), frame_id="camera", data=msg.jpeg, format="jpeg")
        return [(t(topic), ns, img.encode())]
    if topic == keys.BASE_ODOM and isinstance(msg, msgs.Odometry):
        return [(t(topic), ns, _pose(msg.t_s, "odom", msg.x_m, msg.y_m, msg.theta_rad).encode())]
    if topic in (keys.WORLD_POSE, keys.SLAM_POSE) and isinstance(msg, msgs.Pose2D):
        frame = "world" if topic == keys.WORLD_POSE else "map"
        out = [(t(topic), ns, _pose(msg.t_s, frame, msg.x_m, msg.y_m, msg.theta_rad).encode())]
        if topic == keys.WORLD_POSE:
            th = msg.theta_rad
            tf = fm.FrameTransforms(
                transforms=[
                    fm.FrameTransform(
                        timestamp=_stamp(msg.t_s),
                        parent_frame_id="world",
                        child_frame_id="base_link",
                        translation=fm.Vector3(x=msg.x_m, y=msg.y_m, z=0.0),
                        rotation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
                    ),
                    fm.FrameTransform(
                        timestamp=_stamp(msg.t_s),
                        parent_frame_id="base_link",
                        child_frame_id="lidar",
                        translation=fm.Vector3(x=0.0, y=0.0, z=0.2),
                        rotation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                ]
            )
            out.append((t(keys.TF), ns, tf.encode()))
        return out
    if topic == keys.SLAM_MAP and isinstance(msg, msgs.SlamMap):
        g = msg.grid
        data = np.ascontiguousarray(g.data, dtype=np.int8)
        h, w = data.shape
        grid = fm.Grid(
            timestamp=_stamp(msg.t_s),
            frame_id="map",
            pose=fm.Pose(
                position=fm.Vector3(x=g.origin_xy[0], y=g.origin_xy[1], z=0.0),
                orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            column_count=w,
            cell_size=fm.Vector2(x=g.resolution_m, y=g.resolution_m),
            row_stride=w,
            cell_stride=1,
            fields=[fm.PackedElementField(name="occupancy", offset=0, type=fm.PackedElementFieldNumericType.Int8)],
            data=data.tobytes(),
        )
        return [(t(topic), ns, grid.encode())]
    if topic in schemas.JSON_SCHEMAS:
        out = []
        if isinstance(msg, msgs.Event):
            warn = msg.kind.startswith(("safety.", "world.collision", "base.mode"))
            log = fm.Log(
                timestamp=_stamp(msg.t_s),
                level=fm.LogLevel.Warning if warn else fm.LogLevel.Info,
                message=f"{msg.kind}: {msg.detail}".rstrip(": "),
                name=msg.source or "session",
            )
            out.append(("/log", ns, log.encode()))
        return [*out, (t(topic), ns, _json(msg))]
    return []


def recorded(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    got: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with open(path, "rb") as fh:
        for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False):
            got[ch.topic].append((m.log_time, m.data))
    return got


def expected(heard: list[tuple[str, Any]]) -> dict[str, list[tuple[int, bytes]]]:
    want: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    for topic, msg in heard:
        for mcap_topic, ns, data in reference(topic, msg):
            want[mcap_topic].append((ns, data))
    return want


@pytest.fixture(scope="module")
def session_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[tuple[str, Any]], Path]:
    """A short simulated session's recording and every message its bus carried."""
    path = tmp_path_factory.mktemp("writers") / "s.mcap"
    heard: list[tuple[str, Any]] = []
    s = Session(SystemConfig(session=SessionConfig(duration_s=12.0, seed=5, devices="sim")), mcap_path=path)
    s.bus.subscribe_all(lambda topic, msg: heard.append((topic, msg)))
    s.run()
    return heard, path


def test_every_stream_of_a_session_is_recorded_as_before(session_recording) -> None:
    heard, path = session_recording
    got, want = recorded(path), expected(heard)
    kinds = {(topic, type(msg).__name__) for topic, msg in heard}
    for typed in (keys.LIDAR_SCAN, keys.CAMERA_IMAGE, keys.BASE_ODOM, keys.WORLD_POSE, keys.SLAM_POSE, keys.SLAM_MAP):
        assert any(k[0] == typed for k in kinds), f"the session published no {typed}: the test covers too little"
    assert len(want) >= 18 and "/log" in want and "/tf" in want
    assert sorted(got) == sorted(want)
    for topic in want:
        assert len(got[topic]) == len(want[topic]), topic
        bad = [i for i, (a, b) in enumerate(zip(got[topic], want[topic], strict=True)) if a != b]
        assert not bad, f"{topic}: {len(bad)} messages differ, first #{bad[0]}"


def test_odd_messages_are_recorded_as_before(tmp_path: Path) -> None:
    """A message of another type than its topic's, a dict with and without a time, a frame without
    JPEG, a scan without intensities, a non-finite float, an event warning and an unknown topic."""
    heard: list[tuple[str, Any]] = [
        (keys.LIDAR_SCAN, msgs.Pose2D(1.0, 0.0, 0.0, 0.0)),  # not a scan: nothing
        (keys.BASE_ODOM, {"t_s": 1.0}),  # not an Odometry: nothing
        (keys.CAMERA_IMAGE, msgs.CameraFrame(t_s=1.1, width=4, height=3)),  # no JPEG: nothing
        (keys.LIDAR_SCAN, msgs.LaserScan(1.2, 0.0, 0.01, np.array([1.0, np.inf, np.nan], np.float32), 0.1, 12.0, 0.1)),
        (keys.OPERATOR_SENSITIVITY, {"t_s": 1.25, "gain": math.nan, "dead_zone": 0.1}),
        (keys.CONTROL, {"op": "arm"}),  # no time: log time 0
        (keys.EVENTS, msgs.Event(t_s=1.3, kind="safety.stop", detail="", source="")),
        (keys.EVENTS, msgs.Event(t_s=1.31, kind="base.bump", detail="left", source="robot")),
        (keys.EVENTS, {"t_s": 1.32, "kind": "not an Event"}),
        ("no/such/topic", msgs.Pose2D(1.4, 0.0, 0.0, 0.0)),
        (keys.WORLD_POSE, msgs.Pose2D(1.5, 1.0, -2.0, 3.0)),
    ]
    path = tmp_path / "odd.mcap"
    rec = McapRecorder(path)
    for topic, msg in heard:
        rec.on_message(topic, msg)
    rec.close()
    assert rec.counts[keys.LIDAR_SCAN] == 2 and rec.counts["no/such/topic"] == 1
    assert recorded(path) == expected(heard)


def _chunk_sizes(path: Path) -> list[int]:
    """Messages per chunk, in file order."""
    data = path.read_bytes()
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    sizes = []
    for ci in summary.chunk_indexes:
        body = io.BytesIO(data[ci.chunk_start_offset + 9 : ci.chunk_start_offset + ci.chunk_length])
        records = breakup_chunk(Chunk.read(ReadDataStream(body)), validate_crc=True)
        sizes.append(sum(isinstance(r, Message) for r in records))
    return sizes


def test_chunks_are_cut_at_the_same_messages(tmp_path: Path) -> None:
    """544faeb's rule: the first message of a chunk starts it; a chunk goes out after the message
    whose log time is at least ``flush_interval_s`` after that first one's (times need not rise; a
    frame without JPEG records nothing but its time counts)."""
    rng = np.random.default_rng(3)  # log time in seconds; a flush interval long in wall time (no watchdog flush)
    times = np.cumsum(rng.exponential(0.4, 600)) + rng.choice([0.0, -3.0, 20.0], 600, p=[0.9, 0.08, 0.02])
    stream: list[tuple[str, Any, bool]] = []  # topic, message, recorded?
    for k, t in enumerate(times):
        if k % 37 == 5:
            stream.append((keys.CAMERA_IMAGE, msgs.CameraFrame(t_s=float(t), width=2, height=2), False))
        elif k % 53 == 7:
            stream.append((keys.BASE_ODOM, {"t_s": float(t)}, False))  # not recorded and no time for the chunk
        else:
            stream.append((keys.BASE_ODOM, msgs.Odometry(float(t), 0.0, 0.0, 0.0, 0.0, 0.0), True))
    flush_ns = _ns(5.0)
    want, t0, n = [], None, 0
    for topic, msg, rec_it in stream:
        if topic == keys.BASE_ODOM and not rec_it:
            continue
        ns = _ns(msg.t_s)
        n += rec_it
        if t0 is None:
            t0 = ns
        elif ns - t0 >= flush_ns:
            want.append(n)
            t0, n = None, 0
    if n:
        want.append(n)
    assert len(want) > 20
    path = tmp_path / "chunks.mcap"
    rec = McapRecorder(path, flush_interval_s=5.0)
    for topic, msg, _ in stream:
        rec.on_message(topic, msg)
    rec.close()
    assert [s for s in _chunk_sizes(path) if s] == [s for s in want if s]
    assert rec.flushes == len(want) - (n > 0)


def test_compression_is_a_choice_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    paths = {}
    for codec in ("lz4", "zstd", "none"):
        paths[codec] = tmp_path / f"{codec}.mcap"
        rec = McapRecorder(paths[codec], compression=codec)
        for k in range(200):
            rec.on_message(keys.BASE_ODOM, msgs.Odometry(0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0))
        rec.close()
    with open(paths["lz4"], "rb") as fh:
        chunk_codecs = {c.compression for c in make_reader(fh).get_summary().chunk_indexes}
    assert chunk_codecs == {"lz4"}
    assert recorded(paths["lz4"]) == recorded(paths["zstd"]) == recorded(paths["none"])
    with pytest.raises(ValueError, match="compression"):
        McapRecorder(tmp_path / "bad.mcap", compression="gzip")


def test_batching_does_not_change_a_byte(session_recording, tmp_path: Path) -> None:
    """Messages are encoded in batches (``McapRecorder.batch``): the same stream gives the same file,
    byte for byte, encoded one at a time, in batches of 7 or of the default size, or all at close."""
    heard, _path = session_recording
    files = []
    for batch in (1, 7, BATCH, len(heard) + 1):
        path = tmp_path / f"b{batch}.mcap"
        rec = McapRecorder(path, batch=batch)
        for topic, msg in heard:
            rec.on_message(topic, msg)
        rec.close()
        assert sum(rec.counts.values()) == len(heard)
        files.append(path.read_bytes())
    assert len(heard) > 3 * BATCH and len(set(files)) == 1
    with pytest.raises(ValueError, match="batch"):
        McapRecorder(tmp_path / "bad.mcap", batch=0)


def test_a_message_that_cannot_be_encoded_loses_only_itself(tmp_path: Path, caplog) -> None:
    """Encoded in a batch, a message whose encoding raises is logged and counted (``errors``), as the
    bus does with a failing subscriber; the messages around it are recorded."""
    bad = {"t_s": 0.5, "gain": object()}  # neither orjson nor the schema codec takes it
    heard: list[tuple[str, Any]] = [
        (keys.BASE_ODOM, msgs.Odometry(0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0)) for k in range(100)
    ]
    heard.insert(50, (keys.OPERATOR_SENSITIVITY, bad))
    path = tmp_path / "bad.mcap"
    rec = McapRecorder(path, batch=64)
    with caplog.at_level("ERROR", logger="pacavatar.record.recorder"):
        for topic, msg in heard:
            rec.on_message(topic, msg)
        rec.close()
    assert rec.errors == 1 and "operator/sensitivity" in caplog.text
    good = [(t, m) for t, m in heard if m is not bad]
    assert recorded(path) == expected(good)
