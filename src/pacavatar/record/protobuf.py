"""The recorder's laser scans as Foxglove ``LaserScan`` protobuf bytes, made from the wire format.

Built through the SDK's message class (``foxglove.messages.LaserScan``), a scan's 1,000 ranges
become a Python list of floats that native code reads back: about 74 us a scan on this machine
(1,260 scans in a 180-s demo), 28 us here, where the ranges are packed straight from their array.
The recorder logs the bytes on a plain ``foxglove.Channel`` with the SDK's own schema
(``LaserScan.get_schema()``): the same schema and channel records as the SDK's typed channel, and
every message the same bytes as ``LaserScan(...).encode()`` (``tests/record/test_protobuf.py``
checks them against the SDK's, edge values included). The poses and transforms stay with the SDK:
encoded here they were no faster (measured: 12.4 against 11.0 us a ground-truth pose).

The wire format (protobuf, proto3, as the SDK encodes it): fields in field-number order, each a
key (``field << 3 | wire type``: 0 varint, 1 64-bit, 2 length-delimited), a scalar equal to its
default (0, 0.0 and -0.0, an empty string or list) left out, a present sub-message always written
(empty if all its fields are defaults), a repeated double packed (one length-delimited field of
little-endian float64s). Field numbers, from the Foxglove schemas: ``Timestamp`` sec 1, nsec 2
(varints); ``LaserScan`` timestamp 1, frame_id 2, pose 3 (not written), start_angle 4, end_angle 5,
ranges 6, intensities 7.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["laser_scan", "string", "timestamp"]

_F64 = struct.Struct("<d").pack


def _varint(v: int) -> bytes:
    """A non-negative int as a protobuf varint (7 bits a byte, least significant first)."""
    if v < 0x80:
        return bytes((v,))
    out = bytearray()
    while v >= 0x80:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


def _message(key: bytes, payload: bytes) -> bytes:
    """A length-delimited field: ``key`` (one byte, field < 16), the length, the payload."""
    n = len(payload)
    return key + (bytes((n,)) if n < 0x80 else _varint(n)) + payload


def string(field: int, text: str) -> bytes:
    """A string field (left out when empty); a frame id is a constant, built once by the caller."""
    return _message(bytes((field << 3 | 2,)), text.encode()) if text else b""


def timestamp(sec: int, nsec: int) -> bytes:
    """The payload of a ``Timestamp`` (``sec`` and ``nsec`` >= 0, as the SDK requires)."""
    if sec < 0 or nsec < 0:
        raise ValueError(f"a Timestamp's sec and nsec are unsigned: {sec}, {nsec}")
    return (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")


def laser_scan(
    stamp: bytes, frame_id: bytes, start_angle: float, end_angle: float, ranges: np.ndarray, intensities: np.ndarray
) -> bytes:
    """A ``LaserScan`` (no pose): ``ranges`` and ``intensities`` as float64 (the values the SDK
    would get from ``.tolist()`` of the same array), packed."""
    r = np.ascontiguousarray(ranges, dtype="<f8").tobytes()
    i = np.ascontiguousarray(intensities, dtype="<f8").tobytes()
    return (
        _message(b"\x0a", stamp)
        + frame_id
        + (b"\x21" + _F64(start_angle) if start_angle != 0.0 else b"")
        + (b"\x29" + _F64(end_angle) if end_angle != 0.0 else b"")
        + (_message(b"\x32", r) if r else b"")
        + (_message(b"\x3a", i) if i else b"")
    )
