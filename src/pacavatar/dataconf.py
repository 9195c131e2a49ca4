"""Frozen dataclasses from parsed TOML tables: the one validation of every configuration-like file.

``from_dict(cls, table)`` builds ``cls`` over its defaults, checking each field against its type hint
(``bool``, ``int``, ``float``, ``str``, ``Literal[...]``, nested dataclasses, ``tuple[X, ...]`` and
fixed ``tuple[X, Y]``, ``X | None``) and the bounds in its metadata (``bounded(default, lo, hi)``,
``field(metadata=bounds(lo, hi, min_len=n))``). Any problem is a :class:`ConfigError` whose one-line
message names the field path: ``lidar.scan_frequency_hz = 20 is out of range 5..12``,
``obstacles[0].kind is missing``, ``unknown config field 'session.x'``. ``config.py`` (the system's
configuration) and ``world/scenario.py`` (a scenario file) both parse with it.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from typing import Any

__all__ = ["ConfigError", "bounded", "bounds", "from_dict", "to_dict"]


class ConfigError(ValueError):
    """A bad configuration value; the message names the field."""


def bounds(lo: float | None = None, hi: float | None = None, *, min_len: int | None = None) -> dict[str, Any]:
    """Field metadata: every number of the field (each element of a tuple) within ``lo..hi``, and
    at least ``min_len`` elements for a tuple."""
    meta: dict[str, Any] = {}
    if lo is not None or hi is not None:
        meta["range"] = (lo, hi)
    if min_len is not None:
        meta["min_len"] = min_len
    return meta


def bounded(default: Any, lo: float | None = None, hi: float | None = None) -> Any:
    """A dataclass field with a default and a range: ``rate_hz: float = bounded(7.0, 5, 12)``."""
    return dataclasses.field(default=default, metadata=bounds(lo, hi))


def _g(x: float | None) -> str:
    return "" if x is None else f"{x:g}"


def _what(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, vars(sys.modules[cls.__module__]))


def _numbers(value: Any) -> list[float]:
    if isinstance(value, tuple):
        return [x for v in value for x in _numbers(v)]
    return [value] if isinstance(value, int | float) and not isinstance(value, bool) else []


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table, got {value!r}")
        return from_dict(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {_what(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{where} must be a number, got {_what(value)}")
        return float(value)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where} = {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {_what(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            inner = [args[0]] * len(value)
        elif args:
            if len(value) != len(args):
                raise ConfigError(f"{where} must be a list of {len(args)}, got {value!r}")
            inner = list(args)
        else:
            inner = [float] * len(value)
        return tuple(_coerce(v, t, f"{where}[{i}]") for i, (v, t) in enumerate(zip(value, inner)))
    if origin in (types.UnionType, typing.Union):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(tp)):
            return None
        if len(options) == 1:  # X | None: X's own message
            return _coerce(value, options[0], where)
        for a in options:
            try:
                return _coerce(value, a, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where} has the wrong type: {value!r}")
    return value


def _check_bounds(f: dataclasses.Field, raw: Any, value: Any, where: str) -> None:
    n = f.metadata.get("min_len")
    if n is not None and isinstance(value, tuple) and len(value) < n:
        raise ConfigError(f"{where} needs at least {n} items, got {len(value)}")
    rng = f.metadata.get("range")
    if rng is None or value is None:
        return
    lo, hi = rng
    if any((lo is not None and x < lo) or (hi is not None and x > hi) for x in _numbers(value)):
        raise ConfigError(f"{where} = {raw!r} is out of range {_g(lo)}..{_g(hi)}")


def from_dict(cls: type, data: dict, where: str = "") -> Any:
    """Build the dataclass ``cls`` from ``data``, over its defaults; errors name the field.

    A section whose default is not its class's defaults (``field(default_factory=...)``: the live
    robot's session has no SLAM) is built over that default: a table overrides it field by field."""
    return _build(cls, data, where, cls)


def _build(cls: type, data: dict, where: str, make: Any) -> Any:
    """``make(**fields of data)`` (``cls`` itself, or a ``replace`` of a default instance)."""
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            path = f"{where}.{key}" if where else key
            raise ConfigError(f"unknown config field {path!r}")
    if make is cls:
        for name, f in fields.items():
            if name not in data and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where + '.' if where else ''}{name} is missing")
    kw = {}
    for key, value in data.items():
        path = f"{where}.{key}" if where else key
        tp, factory = hints[key], fields[key].default_factory
        default = factory() if factory is not dataclasses.MISSING else None
        if isinstance(value, dict) and dataclasses.is_dataclass(default) and type(default) is tp:
            kw[key] = _build(tp, value, path, lambda d=default, **k: dataclasses.replace(d, **k))
        else:
            kw[key] = _coerce(value, tp, path)
            _check_bounds(fields[key], value, kw[key], path)
    try:
        return make(**kw)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None


def to_dict(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj
