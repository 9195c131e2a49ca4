"""Sessions to MCAP, in Foxglove schemas, so a recording opens in Foxglove as it is.

Streams with a Foxglove schema use it (protobuf): scans as ``foxglove.LaserScan``, camera frames
as ``foxglove.CompressedImage`` (JPEG), poses as ``foxglove.PoseInFrame``, transforms as
``foxglove.FrameTransforms``, events also as ``foxglove.Log``. Streams with no Foxglove schema
(pressure frames, centre of gravity, wheel commands, belt patterns...) are JSON with a JSON
schema (``bus/schemas.py``), which Foxglove plots directly. Log time is the session clock
(seconds since the session started, as nanoseconds): a recording is the same bytes for the same
seed. The effective configuration is written as MCAP metadata and as an attachment.

A recording survives a crash: it is written as ``NAME.mcap.part`` and renamed to ``NAME.mcap``
when closed, and the chunk in progress is written out whenever it spans ``flush_interval_s`` of
log time (deterministic: the same chunks for the same seed) and, by a watchdog thread, whenever
nothing was written for ``2 * flush_interval_s`` of wall time (a live program that goes quiet, or
a session slower than real time). A process killed at any moment leaves a ``.part`` whose
complete chunks ``pacavatar recover`` turns into a finished, indexed MCAP (``record/recover.py``).

Messages are encoded in batches (``BATCH`` of them, or what the watchdog finds every
``flush_interval_s / 2`` of wall time): ``on_message`` only queues a message. The file is the same
bytes; a message reaches the writer a little later (the writer held the chunk in progress in memory
anyway), so a killed process loses at most the queued messages on top of that chunk. Encoding one
message between every two steps of the session cost about twice the CPU of encoding them in a run
(2.1 against 1.0 s of the default 180-s demo, measured in the session), most likely because each
encoding ran with the caches the rest of the loop had left (warm, one at a time, it costs as little).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from pacavatar.bus import keys, schemas
from pacavatar.msgs import (
    BaseState,
    BeltPattern,
    CameraFrame,
    CenterOfGravity,
    Event,
    LaserScan,
    Odometry,
    Pose2D,
    PressureFrame,
    SlamMap,
    WheelCommand,
)
from pacavatar.record import protobuf as pb

if TYPE_CHECKING:
    from foxglove.mcap import MCAPWriter  # imported for real only when a recording starts

__all__ = ["BATCH", "COMPRESSION", "FLUSH_INTERVAL_S", "McapRecorder", "NullRecorder", "part_path", "to_json"]

FLUSH_INTERVAL_S = 1.0  # log time per chunk; the watchdog writes one out after twice this of wall time
BATCH = 256
"""Messages queued before they are encoded: about 0.4 s of a default session's log time (650 a second),
so a killed session loses at most that more than its chunk in progress. Measured in the default 180-s
demo: the recorder's CPU 2.1-2.3 s one at a time, 1.0-1.1 s in batches of 64, 0.9-1.0 of 256, 0.8-1.0 of
1,000."""
COMPRESSION = "lz4"
"""Chunk compression. lz4 rather than the SDK's default zstd: a 200 s default demo's 70 MB of chunks
(two thirds JPEG, which neither shrinks) compress in 0.07 s of CPU instead of 0.3 s (zstd level 3) to
a file 10 % larger (52 MB, 47 MB with zstd), and on the recording thread: the SDK's zstd ran on
threads of its own that each flush, once a second of log time, waited for. Foxglove and the ``mcap``
reader read both."""
log = logging.getLogger(__name__)
_EMPTY = -math.inf  # ``_due_ns`` while no chunk is in progress: the next message starts one
_NO_INTENSITIES = np.zeros(0)
_MISSING = object()
_WARNING_KINDS = ("safety.", "world.collision", "base.mode")  # events recorded as foxglove.Log warnings


def part_path(path: str | Path) -> Path:
    """Where a recording of ``path`` is written until it is closed: ``NAME.mcap.part``."""
    p = Path(path)
    return p.with_name(p.name + ".part")


# JSON messages through orjson, which serialises dataclasses and numpy arrays itself: about 6x faster
# than ``json.dumps(schemas.encode(msg))`` and the same JSON (non-finite floats as null); what orjson
# cannot take goes through the schema codec (``_codec_json``)
_ORJSON_OPTS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _codec_json(msg: Any) -> bytes:
    """JSON bytes of a message through the schema codec (what orjson cannot take)."""
    return json.dumps(schemas.encode(msg), separators=(",", ":")).encode()


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _sec_nsec(t_s: float) -> tuple[int, int]:
    """A log time's ``Timestamp`` fields: whole seconds and nanoseconds (what every writer stamps)."""
    sec = math.floor(t_s)
    return int(sec), int(round((t_s - sec) * 1e9)) % 1_000_000_000


def to_json(msg: Any) -> dict:
    """A JSON-able dict of a message (arrays as lists) — the bus codec's JSON form too."""
    return schemas.encode(msg)


class NullRecorder:
    """No recording (a null object)."""

    path: Path | None = None

    def on_message(self, topic: str, msg: Any) -> None:
        pass

    def close(self) -> None:
        pass


class McapRecorder:
    """Subscribe ``on_message`` to a bus; ``close()`` finishes the file.

    ``path`` is the finished file's name; until ``close()`` the bytes go to ``part_path(path)``.
    """

    def __init__(
        self,
        path: str | Path,
        config: dict | None = None,
        config_toml: str | None = None,
        skip_topics: tuple[str, ...] = (),
        flush_interval_s: float = FLUSH_INTERVAL_S,
        compression: str = COMPRESSION,
        batch: int = BATCH,
    ) -> None:
        import foxglove
        from foxglove import channels as fch
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s = {flush_interval_s} must be > 0")
        codecs = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, "none": None}
        if compression not in codecs:
            raise ValueError(f"compression = {compression!r} must be one of {', '.join(codecs)}")
        if not batch >= 1:
            raise ValueError(f"batch = {batch} must be >= 1")
        self.path = Path(path)
        self.part_path = part_path(self.path)
        self._fox = foxglove
        self._msgs = __import__("foxglove.messages", fromlist=["LaserScan"])
        self._ctx = foxglove.Context()
        self._writer: MCAPWriter | None = foxglove.open_mcap(
            str(self.part_path),
            allow_overwrite=True,
            context=self._ctx,
            # compression_threads=0: with zstd too, the chunk compresses on this thread (no flush waits for others)
            writer_options=MCAPWriteOptions(compression=codecs[compression], compression_threads=0),
        )
        self._flush_ns = int(round(flush_interval_s * 1e9))
        self._flush_wall_s = 2.0 * flush_interval_s
        self._flush_lock = threading.Lock()
        self._batch = batch
        self._queue: deque[tuple[str, Any]] = deque()  # heard, not yet encoded (``_drain``)
        self._drain_lock = threading.Lock()  # one drainer at a time: the messages go out in the order heard
        self._chunk_t0_ns: int | None = None  # log time of the first message of the chunk in progress
        self._due_ns: float = _EMPTY  # a message at or after this log time starts or ends a chunk (_roll)
        self._last_flush_wall = time.monotonic()
        self.flushes = 0
        self.errors = 0  # messages whose encoding raised (logged; the others of their batch are recorded)
        ctx = self._ctx
        t = keys.mcap_topic
        # scans as bytes made by record/protobuf.py on a plain channel with the SDK's own schema (the
        # same schema and channel records as its LaserScanChannel writes, the same message bytes)
        self._scan = foxglove.Channel(
            t(keys.LIDAR_SCAN),
            schema=self._msgs.LaserScan.get_schema(),
            message_encoding="protobuf",
            context=ctx,
        ).base.log
        self._lidar_frame = pb.string(2, "lidar")
        self._image = fch.CompressedImageChannel(t(keys.CAMERA_IMAGE), context=ctx)
        self._odom = fch.PoseInFrameChannel(t(keys.BASE_ODOM), context=ctx)
        self._truth = fch.PoseInFrameChannel(t(keys.WORLD_POSE), context=ctx)
        self._slam_pose = fch.PoseInFrameChannel(t(keys.SLAM_POSE), context=ctx)
        self._tf = fch.FrameTransformsChannel(t(keys.TF), context=ctx)
        self._map = fch.GridChannel(t(keys.SLAM_MAP), context=ctx)
        self._log = fch.LogChannel("/log", context=ctx)
        self._json: dict[str, Any] = {}
        for topic, schema in schemas.JSON_SCHEMAS.items():
            self._json[topic] = foxglove.Channel(
                t(topic),
                schema=foxglove.Schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()),
                message_encoding="json",
                context=ctx,
            )
        self.counts: dict[str, int] = {}
        self._writers = self._make_writers()
        self.skip_topics = frozenset(skip_topics)
        self._lidar_offset = self._msgs.Vector3(x=0.0, y=0.0, z=0.2)  # base_link -> lidar, the same every pose
        self._no_rotation = self._msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        if config is not None:
            self._writer.write_metadata("config", {k: json.dumps(v) for k, v in config.items()})
        if config_toml is not None:
            self._writer.attach(
                log_time=0, create_time=0, name="config.toml", media_type="application/toml", data=config_toml.encode()
            )
        self._writer.flush()  # the header, schemas and configuration reach the file at once
        self._closed = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="mcap-flush", daemon=True)
        self._watchdog.start()

    # -- crash safety ---------------------------------------------------------------------------
    def _flush(self) -> None:
        """Write out the chunk in progress (the caller holds ``_flush_lock``)."""
        if self._writer is None:
            return
        self._writer.flush()
        self._chunk_t0_ns = None
        self._due_ns = _EMPTY
        self._last_flush_wall = time.monotonic()
        self.flushes += 1

    def _roll(self, ns: int) -> None:
        """A message at ``ns`` reached ``_due_ns``: it starts the chunk (an empty one), or the chunk
        spans ``flush_interval_s`` with it and goes out. ``on_message`` compares each message's log
        time with ``_due_ns`` and takes the lock only here, about twice per flush interval."""
        with self._flush_lock:
            if self._chunk_t0_ns is None:
                self._chunk_t0_ns = ns
                self._due_ns = ns + self._flush_ns
            elif ns - self._chunk_t0_ns >= self._flush_ns:
                self._flush()
            else:  # the watchdog flushed meanwhile and a newer chunk began
                self._due_ns = self._chunk_t0_ns + self._flush_ns

    def _watch(self) -> None:
        while not self._closed.wait(self._flush_wall_s / 4):
            self._drain()
            with self._flush_lock:
                if self._chunk_t0_ns is not None and time.monotonic() - self._last_flush_wall >= self._flush_wall_s:
                    self._flush()

    # -- helpers --------------------------------------------------------------------------------
    def _stamp(self, t_s: float):
        sec, nsec = _sec_nsec(t_s)
        return self._msgs.Timestamp(sec=sec, nsec=nsec)

    def _pose(self, t_s: float, frame: str, x: float, y: float, th: float):
        m = self._msgs
        return m.PoseInFrame(
            timestamp=self._stamp(t_s),
            frame_id=frame,
            pose=m.Pose(
                position=m.Vector3(x=x, y=y, z=0.0),
                orientation=m.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
            ),
        )

    # -- the sink -------------------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any) -> None:
        """Record ``msg``: queue it; every ``batch`` messages the queue is encoded (``_drain``)."""
        if topic in self.skip_topics:
            return
        queue = self._queue
        queue.append((topic, msg))
        if len(queue) >= self._batch:
            self._drain()

    def _drain(self) -> None:
        """Encode the queued messages, in the order heard: each topic has its writer (``_writers``),
        which returns the message's log time, or None when it recorded nothing (a message of another
        type than its topic's). ``counts`` counts what was drained (all of it after ``close()``)."""
        with self._drain_lock:
            queue, counts, writers = self._queue, self.counts, self._writers
            pop = queue.popleft
            while queue:  # (deque: a thread may append meanwhile; this takes it too)
                topic, msg = pop()
                counts[topic] = counts.get(topic, 0) + 1
                write = writers.get(topic)
                if write is not None:
                    try:
                        ns = write(msg)
                    except Exception:  # as the bus does with a failing subscriber: logged, counted, go on
                        self.errors += 1
                        log.exception("recorder: %s message %r not recorded", topic, type(msg).__name__)
                        continue
                    if ns is not None and ns >= self._due_ns:
                        self._roll(ns)

    def _make_writers(self) -> dict[str, Callable[[Any], int | None]]:
        writers: dict[str, Callable[[Any], int | None]] = {
            keys.LIDAR_SCAN: self._write_scan,
            keys.CAMERA_IMAGE: self._write_image,
            keys.BASE_ODOM: self._write_odom,
            keys.WORLD_POSE: self._write_truth,
            keys.SLAM_POSE: self._write_slam_pose,
            keys.SLAM_MAP: self._write_map,
        }
        for topic, channel in self._json.items():
            writers.setdefault(topic, self._json_writer(channel))
        return writers

    def _json_writer(self, channel: Any) -> Callable[[Any], int | None]:
        """The writer of a JSON topic: the message's JSON (orjson, else ``_codec_json``) straight into the channel's
        native ``log`` (``foxglove.Channel.log`` in Python only checks the type of what it is given,
        bytes here), and an ``Event`` also as a ``foxglove.Log``."""
        log = channel.base.log
        on_event = self._write_log
        dumps, opts = orjson.dumps, _ORJSON_OPTS
        missing = _MISSING

        def write(msg: Any) -> int:  # (hot: most of a session's messages; _ns inlined)
            if isinstance(msg, dict):
                ns = _ns(msg["t_s"]) if "t_s" in msg else 0
            else:
                t_s: Any = getattr(msg, "t_s", missing)
                if t_s is missing:
                    ns = 0
                else:
                    ns = int(round(t_s * 1e9))
                    if isinstance(msg, Event):
                        on_event(msg, ns)
            try:
                data = dumps(msg, option=opts)
            except TypeError:
                data = _codec_json(msg)
            log(data, ns, None)
            return ns

        return write

    def _write_log(self, msg: Event, ns: int) -> None:
        m = self._msgs
        level = m.LogLevel.Warning if msg.kind.startswith(_WARNING_KINDS) else m.LogLevel.Info
        self._log.log(
            m.Log(
                timestamp=self._stamp(msg.t_s),
                level=level,
                message=f"{msg.kind}: {msg.detail}".rstrip(": "),
                name=msg.source or "session",
            ),
            log_time=ns,
        )

    def _write_scan(self, msg: Any) -> int | None:
        if not isinstance(msg, LaserScan):
            return None
        ns = _ns(msg.t_s)
        n = len(msg.ranges_m)
        data = pb.laser_scan(
            pb.timestamp(*_sec_nsec(msg.t_s)),
            self._lidar_frame,
            msg.angle_min_rad,
            msg.angle_min_rad + msg.angle_increment_rad * max(0, n - 1),
            msg.ranges_m,
            _NO_INTENSITIES if msg.intensities is None else msg.intensities,
        )
        self._scan(data, ns, None)
        return ns

    def _write_image(self, msg: Any) -> int | None:
        if not isinstance(msg, CameraFrame):
            return None
        ns = _ns(msg.t_s)
        if msg.jpeg is not None:  # a frame without JPEG records nothing, but its time still counts for the chunk
            self._image.log(
                self._msgs.CompressedImage(
                    timestamp=self._stamp(msg.t_s), frame_id="camera", data=msg.jpeg, format="jpeg"
                ),
                log_time=ns,
            )
        return ns

    def _write_odom(self, msg: Any) -> int | None:
        if not isinstance(msg, Odometry):
            return None
        ns = _ns(msg.t_s)
        self._odom.log(self._pose(msg.t_s, "odom", msg.x_m, msg.y_m, msg.theta_rad), log_time=ns)
        return ns

    def _write_truth(self, msg: Any) -> int | None:
        """Ground truth as a pose and as the transforms world -> base_link -> lidar, with one
        timestamp and one rotation (the SDK copies what a message is built from, so shared parts
        give the same bytes for a third of the objects)."""
        if not isinstance(msg, Pose2D):
            return None
        m = self._msgs
        ns = _ns(msg.t_s)
        stamp = self._stamp(msg.t_s)
        th = msg.theta_rad
        rot = m.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))
        where = m.Vector3(x=msg.x_m, y=msg.y_m, z=0.0)
        self._truth.log(
            m.PoseInFrame(timestamp=stamp, frame_id="world", pose=m.Pose(position=where, orientation=rot)),
            log_time=ns,
        )
        self._tf.log(
            m.FrameTransforms(
                transforms=[
                    m.FrameTransform(
                        timestamp=stamp,
                        parent_frame_id="world",
                        child_frame_id="base_link",
                        translation=where,
                        rotation=rot,
                    ),
                    m.FrameTransform(
                        timestamp=stamp,
                        parent_frame_id="base_link",
                        child_frame_id="lidar",
                        translation=self._lidar_offset,
                        rotation=self._no_rotation,
                    ),
                ]
            ),
            log_time=ns,
        )
        return ns

    def _write_slam_pose(self, msg: Any) -> int | None:
        if not isinstance(msg, Pose2D):
            return None
        ns = _ns(msg.t_s)
        self._slam_pose.log(self._pose(msg.t_s, "map", msg.x_m, msg.y_m, msg.theta_rad), log_time=ns)
        return ns

    def _write_map(self, msg: Any) -> int | None:
        if not isinstance(msg, SlamMap):
            return None
        m = self._msgs
        ns = _ns(msg.t_s)
        g = msg.grid
        data = np.ascontiguousarray(g.data, dtype=np.int8)
        h, w = data.shape
        self._map.log(
            m.Grid(
                timestamp=self._stamp(msg.t_s),
                frame_id="map",
                pose=m.Pose(
                    position=m.Vector3(x=g.origin_xy[0], y=g.origin_xy[1], z=0.0),
                    orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                column_count=w,
                cell_size=m.Vector2(x=g.resolution_m, y=g.resolution_m),
                row_stride=w,
                cell_stride=1,
                fields=[m.PackedElementField(name="occupancy", offset=0, type=m.PackedElementFieldNumericType.Int8)],
                data=data.tobytes(),
            ),
            log_time=ns,
        )
        return ns

    def close(self) -> None:
        """Finish the file (summary, indexes) and give it its name."""
        self._closed.set()
        self._drain()
        with self._flush_lock:
            if self._writer is None:
                return
            self._writer.close()
            self._writer = None
        self.part_path.replace(self.path)


# Keep the set of message types recorded as JSON discoverable for tests.
JSON_TYPES = (PressureFrame, CenterOfGravity, WheelCommand, BaseState, BeltPattern, Event)
