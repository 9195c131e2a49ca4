"""JSON forms and JSON schemas of the messages that have no Foxglove schema.

One codec for recordings and the bus: ``encode(msg) -> dict`` and ``decode(type_name, dict)``.
Schema names carry a version (``pacavatar.PressureFrame.v1``) so outside tools can decode them and
a changed message gets a new name rather than silently new meaning.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from pacavatar import msgs
from pacavatar.bus import keys

__all__ = ["JSON_SCHEMAS", "MESSAGE_TYPES", "SCHEMA_VERSION", "encode", "decode", "CodecError"]

SCHEMA_VERSION = 1

MESSAGE_TYPES: dict[str, type] = {
    cls.__name__: cls
    for cls in (
        msgs.PressureFrame,
        msgs.CenterOfGravity,
        msgs.WheelCommand,
        msgs.BaseState,
        msgs.Odometry,
        msgs.Pose2D,
        msgs.LaserScan,
        msgs.CameraFrame,
        msgs.BeltPattern,
        msgs.GazeSample,
        msgs.Event,
        msgs.PerceptualGraph,
        msgs.SlamPrior,
    )
}

_ARRAY_DTYPES = {
    ("PressureFrame", "counts"): np.uint16,
    ("BeltPattern", "intensities"): np.uint8,
    ("LaserScan", "ranges_m"): np.float32,
    ("LaserScan", "intensities"): np.float32,
    ("PerceptualGraph", "nodes"): np.float64,
    ("PerceptualGraph", "edges"): np.int64,
    ("PerceptualGraph", "attention"): np.float64,
}
_POINT_ARRAYS = {("PerceptualGraph", "nodes"), ("PerceptualGraph", "edges"), ("PerceptualGraph", "attention")}
"""(n, 2) arrays: JSON lists of pairs (an empty one decodes to shape (0, 2))."""


class CodecError(ValueError):
    """A message that does not match its schema."""


_FIELDS: dict[type, tuple[str, ...]] = {}


def encode(msg: Any) -> dict:
    """A JSON-able dict of a message (numpy arrays as lists, non-finite floats as null).

    Hot: every recorded message passes here, so field names are cached per class and arrays
    go through ``tolist`` (non-finite values are replaced only when there are any).
    """
    if isinstance(msg, dict):
        return msg
    cls = type(msg)
    names = _FIELDS.get(cls)
    if names is None:
        names = _FIELDS[cls] = tuple(f.name for f in dataclasses.fields(msg))
    out: dict[str, Any] = {}
    for name in names:
        v = getattr(msg, name)
        t = type(v)
        if t is float:
            if v != v or v in (_INF, -_INF):
                v = None
        elif t is np.ndarray:
            if v.dtype.kind == "f" and not np.isfinite(v).all():
                v = [None if not math.isfinite(x) else x for x in v.tolist()]
            else:
                v = v.tolist()
        elif t is bytes:
            continue  # binary payloads (JPEG) travel in their own Foxglove channel
        elif t is tuple:
            v = list(v)
        elif isinstance(v, np.integer):
            v = int(v)
        elif isinstance(v, np.floating):
            v = float(v) if np.isfinite(v) else None
        out[name] = v
    return out


_INF = float("inf")


def decode(type_name: str, data: dict) -> Any:
    """Rebuild a message from its JSON form; raises CodecError naming what is wrong."""
    cls = MESSAGE_TYPES.get(type_name)
    if cls is None:
        raise CodecError(f"unknown message type {type_name!r}")
    if not isinstance(data, dict):
        raise CodecError(f"{type_name}: expected an object, got {type(data).__name__}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        if f.name not in data:
            if has_default:
                continue
            raise CodecError(f"{type_name}: missing field {f.name!r}")
        v = data[f.name]
        dt = _ARRAY_DTYPES.get((type_name, f.name))
        try:
            if (type_name, f.name) in _POINT_ARRAYS:
                v = _pairs(v, dt)
            else:
                v = _coerce(str(f.type), dt, v)  # msgs postpones annotations: the type is its source text
        except (TypeError, ValueError) as exc:
            raise CodecError(f"{type_name}.{f.name}: {exc}") from None
        kwargs[f.name] = v
    if type_name == "PressureFrame" and len(kwargs["counts"]) != msgs.N_FSR:
        raise CodecError(f"PressureFrame.counts: expected {msgs.N_FSR} values, got {len(kwargs['counts'])}")
    if type_name == "BaseState" and len(kwargs["cliffs"]) != 4:
        raise CodecError("BaseState.cliffs: expected 4 values")
    if type_name == "BeltPattern" and len(kwargs["intensities"]) != msgs.N_BELT:
        raise CodecError(f"BeltPattern.intensities: expected {msgs.N_BELT} values")
    return cls(**kwargs)


def _pairs(v: Any, dt: Any) -> np.ndarray:
    """A JSON list of [a, b] pairs as an (n, 2) array of ``dt``; anything else raises ValueError."""
    if not isinstance(v, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in p)
        for p in v
    ):
        raise ValueError("expected a list of [number, number] pairs")
    if np.dtype(dt).kind == "i" and not all(isinstance(x, int) for p in v for x in p):
        raise ValueError("expected integer pairs (row indices)")
    a = np.asarray(v, dtype=dt).reshape(-1, 2)
    if not np.isfinite(a).all():
        raise ValueError("non-finite coordinate")
    return a


def _coerce(ftype: str, dt: Any, v: Any) -> Any:
    """Check and convert one JSON value to the field's declared type."""
    if dt is not None:
        return None if v is None else np.asarray([np.nan if x is None else x for x in v], dtype=dt)
    if ftype == "float":
        if v is None:
            return float("nan")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"not a number: {v!r}")
        return float(v)
    if ftype == "int":
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
            raise ValueError(f"not an integer: {v!r}")
        return int(v)
    if ftype == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"not a boolean: {v!r}")
        return v
    if ftype == "str":
        if not isinstance(v, str):
            raise ValueError(f"not a string: {v!r}")
        return v
    if ftype.startswith("tuple"):
        if not isinstance(v, list):
            raise ValueError(f"not a list: {v!r}")
        return tuple(bool(x) if "bool" in ftype else x for x in v)
    if ftype == "dict":
        if not isinstance(v, dict):
            raise ValueError(f"not an object: {v!r}")
        return v
    return v


def _schema(title: str, props: dict[str, Any], required: list[str]) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"pacavatar.{title}.v{SCHEMA_VERSION}",
        "type": "object",
        "properties": props,
        "required": required,
    }


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_BOOL = {"type": "boolean"}
_STR = {"type": "string"}

JSON_SCHEMAS: dict[str, dict] = {
    keys.MAT_PRESSURE: _schema(
        "PressureFrame",
        {
            "t_s": _NUM,
            "seq": _INT,
            "counts": {"type": "array", "items": _INT, "minItems": 16, "maxItems": 16},
            "board_time_us": _INT,
        },
        ["t_s", "seq", "counts"],
    ),
    keys.OPERATOR_COG: _schema(
        "CenterOfGravity",
        {"t_s": _NUM, "x_m": _NUM, "y_m": _NUM, "total_load": _NUM, "nx": _NUM, "ny": _NUM, "valid": _BOOL},
        ["t_s", "x_m", "y_m", "total_load"],
    ),
    keys.BASE_CMD: _schema(
        "WheelCommand",
        {"t_s": _NUM, "seq": _INT, "right_pwm": _INT, "left_pwm": _INT},
        ["t_s", "seq", "right_pwm", "left_pwm"],
    ),
    keys.BASE_CMD_SENT: _schema(
        "WheelCommand",
        {"t_s": _NUM, "seq": _INT, "right_pwm": _INT, "left_pwm": _INT},
        ["t_s", "seq", "right_pwm", "left_pwm"],
    ),
    keys.BASE_STATE: _schema(
        "BaseState",
        {
            "t_s": _NUM,
            "mode": _INT,
            "bump_left": _BOOL,
            "bump_right": _BOOL,
            "wheel_drop_left": _BOOL,
            "wheel_drop_right": _BOOL,
            "cliffs": {"type": "array", "items": _BOOL},
            "left_encoder": _INT,
            "right_encoder": _INT,
            "voltage_mv": _INT,
            "current_ma": _INT,
            "battery_charge_mah": _INT,
            "battery_capacity_mah": _INT,
        },
        ["t_s", "mode"],
    ),
    keys.BELT_PATTERN: _schema(
        "BeltPattern",
        {"t_s": _NUM, "intensities": {"type": "array", "items": _INT, "minItems": 8, "maxItems": 8}, "ttl_ms": _INT},
        ["t_s", "intensities"],
    ),
    keys.EVENTS: _schema(
        "Event",
        {"t_s": _NUM, "kind": _STR, "detail": _STR, "source": _STR, "data": {"type": "object"}},
        ["t_s", "kind"],
    ),
    keys.OPERATOR_SENSITIVITY: _schema(
        "Sensitivity", {"t_s": _NUM, "gain": _NUM, "dead_zone": _NUM, "smoothing": _NUM, "mode": _STR}, ["t_s"]
    ),
    keys.OPERATOR_GAZE: _schema("GazeSample", {"t_s": _NUM, "x": _NUM, "y": _NUM, "valid": _BOOL}, ["t_s", "x", "y"]),
    keys.LINE_OBSERVATION: _schema(
        "LineObservation", {"t_s": _NUM, "visible": _BOOL, "lateral_m": _NUM, "heading_rad": _NUM}, ["t_s", "visible"]
    ),
    keys.CONTROL: _schema(
        "ControlRequest",
        {
            "t_s": _NUM,
            "request": {"enum": ["arm", "disarm", "lease", "release"]},
            "reason": _STR,
            "operator": _STR,
            "claim": _STR,  # recorded as "tag:<public tag>" (act/lease.py redact)
            "seq_base": _INT,
            "takeover": _BOOL,
        },
        ["t_s", "request"],
    ),
    keys.LINK_STATUS: _schema("RobotStatus", {"t_s": _NUM}, []),
    keys.ROBOT_ASSIST: _schema(
        "ObstacleAssist",
        {
            "t_s": _NUM,
            "level": {"enum": ["off", "slow", "stop"]},
            "state": {"enum": ["off", "clear", "slow", "stop", "unknown"]},
            "scale": _NUM,
            "clearance_m": {"type": ["number", "null"]},
            "bearing_deg": {"type": ["number", "null"]},
            "min_clearance_m": {"type": ["number", "null"]},
            "slow_downs": _INT,
            "stops": _INT,
        },
        ["t_s", "level", "state"],
    ),
    keys.COGNITION_GRAPH: _schema(
        "PerceptualGraph",
        {
            "t_s": _NUM,
            "frame_id": {"enum": ["map", "world"]},
            "nodes": {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}},
            "edges": {"type": "array", "items": {"type": "array", "items": _INT, "minItems": 2, "maxItems": 2}},
            "attention": {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}},
        },
        ["t_s", "frame_id", "nodes", "edges", "attention"],
    ),
    keys.OPERATOR_WAYPOINT: _schema(
        "WaypointPlan",
        {
            "t_s": _NUM,
            "mode": {"enum": ["lean", "waypoint"]},
            "state": {"enum": ["idle", "following", "reached", "cancelled", "no_path"]},
            "goal": {"type": ["array", "null"], "items": _NUM},
            "path": {"type": "array", "items": {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}},
            "via": {"enum": ["", "direct", "gng"]},
            "length_m": {"type": ["number", "null"]},
            "detail": _STR,
        },
        ["t_s", "mode", "state"],
    ),
    keys.SLAM_PRIOR: _schema(
        "SlamPrior",
        {
            "t_s": _NUM,
            "map_id": _STR,
            "resolution_m": _NUM,
            "origin_x_m": _NUM,
            "origin_y_m": _NUM,
            "width": _INT,
            "height": _INT,
            "logodds_zlib": {"type": "string", "contentEncoding": "base64"},
            "node_xy_m": {"type": "array", "items": _NUM},
            "claim": _STR,
        },
        ["t_s", "map_id", "resolution_m", "origin_x_m", "origin_y_m", "width", "height", "logodds_zlib"],
    ),
    keys.TIME_PING: _schema("TimePing", {"t_op_s": _NUM, "n": _INT}, ["t_op_s", "n"]),
    keys.TIME_PONG: _schema("TimePong", {"t_op_s": _NUM, "n": _INT, "t_robot_s": _NUM}, ["t_op_s", "n", "t_robot_s"]),
}

# The message type recorded on each JSON topic (for the reader).
JSON_TOPIC_TYPES: dict[str, str] = {
    keys.MAT_PRESSURE: "PressureFrame",
    keys.OPERATOR_COG: "CenterOfGravity",
    keys.BASE_CMD: "WheelCommand",
    keys.BASE_CMD_SENT: "WheelCommand",
    keys.BASE_STATE: "BaseState",
    keys.BELT_PATTERN: "BeltPattern",
    keys.EVENTS: "Event",
    keys.OPERATOR_GAZE: "GazeSample",
    keys.COGNITION_GRAPH: "PerceptualGraph",
    keys.SLAM_PRIOR: "SlamPrior",
}
