"""Pure codec of the FSR16 (mattress) and VIB8 (belt) board protocol: bytes <-> typed frames, no I/O.

Everything here follows ``shared/protocols/boards.md``:

* Framing (boards.md "Framing"): each frame is COBS-encoded and ends with one ``0x00`` delimiter.
  Before encoding a frame is ``type (u8) | seq (u8) | payload | crc (u16 little-endian)``.
* CRC (boards.md "Framing"): CRC-16/CCITT-FALSE, poly 0x1021, init 0xFFFF, no reflection, no final
  XOR, over type, seq and payload. Check value of ``b"123456789"`` is 0x29B1.
* A decoded frame longer than 254 bytes, with a bad CRC, an unknown type or a payload length that
  does not match its type is dropped and counted; a gap in ``seq`` counts as lost frames.

The streaming :class:`StreamDecoder` takes arbitrary chunks (split anywhere), resynchronises at the
next ``0x00`` whatever came before, and counts ``ok`` / ``dropped`` (by reason) / ``lost``.

Speed: the mattress streams 100-200 frames/s. The hot path therefore uses C-level byte operations:
``bytes.split`` finds delimiters, COBS blocks are copied with slices (one Python step per zero byte,
not per byte), and the CRC uses :func:`binascii.crc_hqx`, CPython's table-driven CRC-16 with
polynomial 0x1021 MSB-first; started at 0xFFFF it *is* CRC-16/CCITT-FALSE. The module's own
table-driven :func:`crc16_ccitt_false` (table built here from the polynomial) is the readable
reference; the tests check the two agree on random data.
"""

from __future__ import annotations

import binascii
import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

import numpy as np

__all__ = [
    "Ack",
    "BOARD_TO_HOST",
    "CRC16_TABLE",
    "CobsError",
    "DropReason",
    "ErrorCode",
    "ErrorFrame",
    "FSR16_ACCEPTS",
    "Frame",
    "FrameError",
    "FrameType",
    "GetInfo",
    "HOST_TO_BOARD",
    "Info",
    "MAX_DECODED_LEN",
    "MAX_ENCODED_LEN",
    "Sample",
    "SetRate",
    "SetVibration",
    "Start",
    "Stop",
    "StreamDecoder",
    "VIB8_ACCEPTS",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "crc16_ccitt_false",
    "decode_frame",
    "encode_frame",
    "encode_raw",
    "parse_frame",
]

# --- constants from boards.md ------------------------------------------------------------------

MAX_DECODED_LEN = 254
"""A decoded frame longer than this is dropped (boards.md "Framing")."""
MAX_ENCODED_LEN = MAX_DECODED_LEN + 1
"""COBS adds one byte to a frame of at most 254 bytes; a longer run without 0x00 is damage."""
SEQ_MOD = 256
"""``seq`` is a u8 that wraps 255 -> 0."""
BOARD_TIME_MOD = 1 << 32
"""SAMPLE board time is a u32 in microseconds that wraps."""
RATE_MIN_HZ = 10
RATE_MAX_HZ = 200
INFO_MAX_LEN = 200
N_FSR_CHANNELS = 16
N_BELT_MOTORS = 8
TTL_ZERO_MEANS_MS = 500
"""A SET_VIBRATION time-to-live of 0 means 500 ms (boards.md "Frame types")."""


class FrameType(IntEnum):
    """Frame types (boards.md "Frame types")."""

    GET_INFO = 0x01
    SET_RATE = 0x02
    START = 0x03
    STOP = 0x04
    SAMPLE = 0x10
    INFO = 0x11
    SET_VIBRATION = 0x20
    ACK = 0x21
    ERROR = 0x7F


class ErrorCode(IntEnum):
    """ERROR frame codes (boards.md "Frame types")."""

    BAD_CRC = 1
    BAD_LENGTH = 2
    UNKNOWN_TYPE = 3
    OUT_OF_RANGE = 4


class DropReason:
    """Why a frame was dropped; the keys of :attr:`StreamDecoder.dropped`."""

    COBS = "cobs"  # the COBS code bytes point past the end of the frame
    TOO_LONG = "too_long"  # decoded > 254 bytes (or > 255 encoded bytes with no delimiter)
    SHORT = "short"  # fewer than type + seq + crc (4 bytes)
    CRC = "crc"
    UNKNOWN_TYPE = "unknown_type"
    BAD_LENGTH = "bad_length"  # payload length does not match the type

    ALL: ClassVar[tuple[str, ...]] = (COBS, TOO_LONG, SHORT, CRC, UNKNOWN_TYPE, BAD_LENGTH)


DROP_TO_ERROR_CODE: dict[str, ErrorCode] = {
    DropReason.COBS: ErrorCode.BAD_CRC,  # damaged bytes: the board reports them as a bad frame
    DropReason.CRC: ErrorCode.BAD_CRC,
    DropReason.TOO_LONG: ErrorCode.BAD_LENGTH,
    DropReason.SHORT: ErrorCode.BAD_LENGTH,
    DropReason.BAD_LENGTH: ErrorCode.BAD_LENGTH,
    DropReason.UNKNOWN_TYPE: ErrorCode.UNKNOWN_TYPE,
}
"""What ERROR code a board answers a dropped host frame with."""

# --- CRC-16/CCITT-FALSE ------------------------------------------------------------------------

CRC16_POLY = 0x1021
CRC16_INIT = 0xFFFF


def _make_crc16_table(poly: int) -> tuple[int, ...]:
    """The 256-entry MSB-first table: entry ``b`` is the CRC register after shifting ``b << 8``."""
    table = []
    for byte in range(256):
        reg = byte << 8
        for _ in range(8):
            reg = ((reg << 1) ^ poly) if reg & 0x8000 else (reg << 1)
            reg &= 0xFFFF
        table.append(reg)
    return tuple(table)


CRC16_TABLE: tuple[int, ...] = _make_crc16_table(CRC16_POLY)


def crc16_ccitt_false(data: bytes | bytearray | memoryview, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (table-driven reference: one table look-up per byte).

    No input/output reflection, no final XOR; ``crc16_ccitt_false(b"123456789") == 0x29B1``.
    """
    table = CRC16_TABLE
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


_crc_hqx = binascii.crc_hqx


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data``, fast path (CPython's table-driven C ``crc_hqx``)."""
    return _crc_hqx(data, CRC16_INIT)


# --- COBS --------------------------------------------------------------------------------------


_CODE_BYTE: tuple[bytes, ...] = tuple(bytes((code,)) for code in range(256))
"""``_CODE_BYTE[n]`` is the one-byte ``bytes`` of ``n`` (a COBS code byte, without building it)."""


class CobsError(ValueError):
    """The bytes are not a valid COBS encoding (a code byte points past the end, or a 0x00)."""


def cobs_encode(data: bytes | bytearray) -> bytes:
    """COBS-encode ``data`` (no trailing delimiter).

    The data is read as runs of non-zero bytes, each ended by a zero (the last run by an implied
    zero that is not sent). A run becomes ``len+1`` followed by its bytes; a run of 254 bytes or
    more is first cut into 0xFF blocks (254 bytes, no zero after them). As in Cheshire & Baker's
    paper, a last run that ends exactly on a 0xFF block gets no empty ``0x01`` block after it.
    """
    data = bytes(data)
    if len(data) < 254:  # no run can fill a 0xFF block (every frame of boards.md): one join
        return b"".join([_CODE_BYTE[len(run) + 1] + run for run in data.split(b"\x00")])
    out = bytearray()
    runs = data.split(b"\x00")
    last = len(runs) - 1
    for i, run in enumerate(runs):
        while len(run) >= 254:
            out.append(0xFF)
            out += run[:254]
            run = run[254:]
            if not run and i == last:
                return bytes(out)
        out.append(len(run) + 1)
        out += run
    return bytes(out)


def cobs_decode(enc: bytes | bytearray | memoryview) -> bytes:
    """Decode one COBS-encoded frame (delimiter already removed). Raises :class:`CobsError`.

    Without 0xFF blocks (every frame shorter than 254 bytes) the decoded frame is ``enc[1:]``
    with a zero where each following code byte stood, so only the code bytes are visited.
    """
    n = len(enc)
    if n == 0:
        return b""
    if 0 in enc:  # a 0x00 cannot be in a COBS body
        raise CobsError("0x00 inside a COBS frame")
    out = bytearray(enc)
    i = 0
    code = out[0]
    while True:
        if code == 0xFF:
            return _cobs_decode_blocks(bytes(enc))
        i += code
        if i >= n:
            if i > n:
                raise CobsError(f"COBS code {code} points past the end ({n} bytes)")
            break
        code = out[i]
        out[i] = 0  # the implied zero that ended the previous block
    del out[0]
    return bytes(out)


def _cobs_decode_blocks(enc: bytes) -> bytes:
    """General COBS decode, block by block (0xFF blocks carry no implied zero)."""
    n = len(enc)
    parts: list[bytes] = []
    i = 0
    while True:
        code = enc[i]
        end = i + code
        if end > n:
            raise CobsError(f"COBS code {code} at {i} points past the end ({n} bytes)")
        parts.append(enc[i + 1 : end])
        if end == n:
            break
        if code != 0xFF:
            parts.append(b"\x00")
        i = end
    return b"".join(parts)


# --- typed frames ------------------------------------------------------------------------------


class FrameError(ValueError):
    """A decoded frame that must be dropped. ``reason`` is a :class:`DropReason` value; ``seq`` is
    the frame's seq byte when there was one (for the ERROR answer), else ``None``."""

    def __init__(self, reason: str, detail: str, seq: int | None = None) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.seq = seq


@dataclass(frozen=True, slots=True)
class Frame:
    """Base of every typed frame: ``seq`` is the sender's u8 sequence number."""

    TYPE: ClassVar[FrameType]
    PAYLOAD_LEN: ClassVar[int | None]  # None: variable (INFO)

    seq: int

    def payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> Frame:
        return cls(seq)


@dataclass(frozen=True, slots=True)
class GetInfo(Frame):
    """Host -> board: ask for INFO."""

    TYPE: ClassVar[FrameType] = FrameType.GET_INFO
    PAYLOAD_LEN: ClassVar[int | None] = 0


@dataclass(frozen=True, slots=True)
class SetRate(Frame):
    """Host -> FSR16: sample rate in Hz (u8, valid 10..200; the board checks the range)."""

    TYPE: ClassVar[FrameType] = FrameType.SET_RATE
    PAYLOAD_LEN: ClassVar[int | None] = 1
    rate_hz: int = 100

    def payload(self) -> bytes:
        return bytes((self.rate_hz & 0xFF,))

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> SetRate:
        return cls(seq, payload[0])


@dataclass(frozen=True, slots=True)
class Start(Frame):
    """Host -> board: FSR16 starts streaming SAMPLE frames."""

    TYPE: ClassVar[FrameType] = FrameType.START
    PAYLOAD_LEN: ClassVar[int | None] = 0


@dataclass(frozen=True, slots=True)
class Stop(Frame):
    """Host -> board: stop streaming (FSR16) / stop the motors (VIB8)."""

    TYPE: ClassVar[FrameType] = FrameType.STOP
    PAYLOAD_LEN: ClassVar[int | None] = 0


_SAMPLE = struct.Struct("<I16H")
_U16LE = np.dtype("<u2")


@dataclass(frozen=True, slots=True, eq=False)
class Sample(Frame):
    """FSR16 -> host: u32 board time in µs (wraps), then 16 × u16 raw ADC counts (36 bytes).

    ``counts`` is a read-only (16,) uint16 array; two Samples are equal when their fields are.
    """

    TYPE: ClassVar[FrameType] = FrameType.SAMPLE
    PAYLOAD_LEN: ClassVar[int | None] = 36
    board_time_us: int = 0
    counts: np.ndarray = None  # type: ignore[assignment]

    def payload(self) -> bytes:
        counts = np.asarray(self.counts).astype(np.uint16, copy=False)
        if counts.shape != (N_FSR_CHANNELS,):
            raise ValueError(f"SAMPLE needs {N_FSR_CHANNELS} counts, got shape {counts.shape}")
        return _SAMPLE.pack(self.board_time_us % BOARD_TIME_MOD, *counts.tolist())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sample):
            return NotImplemented
        return (
            self.seq == other.seq
            and self.board_time_us == other.board_time_us
            and np.array_equal(self.counts, other.counts)
        )

    __hash__ = None  # type: ignore[assignment]  # equal by value, and the counts are an array

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> Sample:
        t_us = payload[0] | (payload[1] << 8) | (payload[2] << 16) | (payload[3] << 24)
        return cls(seq, t_us, np.frombuffer(payload, dtype=_U16LE, count=N_FSR_CHANNELS, offset=4))


@dataclass(frozen=True, slots=True)
class Info(Frame):
    """Board -> host: UTF-8 JSON, at most 200 bytes (``text``); :meth:`fields` parses it."""

    TYPE: ClassVar[FrameType] = FrameType.INFO
    PAYLOAD_LEN: ClassVar[int | None] = None
    text: str = "{}"

    def payload(self) -> bytes:
        data = self.text.encode("utf-8")
        if len(data) > INFO_MAX_LEN:
            raise ValueError(f"INFO payload is {len(data)} bytes (at most {INFO_MAX_LEN})")
        return data

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> Info:
        return cls(seq, payload.decode("utf-8", errors="replace"))

    @classmethod
    def of(cls, seq: int, fields: dict) -> Info:
        return cls(seq, json.dumps(fields, separators=(",", ":")))

    def fields(self) -> dict:
        """The JSON object; raises ``ValueError`` if the text is not a JSON object."""
        value = json.loads(self.text)
        if not isinstance(value, dict):
            raise ValueError(f"INFO is not a JSON object: {self.text!r}")
        return value


@dataclass(frozen=True, slots=True)
class SetVibration(Frame):
    """Host -> VIB8: 8 × u8 intensity 0..255, then u16 time-to-live in ms (0 means 500)."""

    TYPE: ClassVar[FrameType] = FrameType.SET_VIBRATION
    PAYLOAD_LEN: ClassVar[int | None] = 10
    intensities: tuple[int, ...] = (0,) * N_BELT_MOTORS
    ttl_ms: int = 250

    def payload(self) -> bytes:
        if len(self.intensities) != N_BELT_MOTORS:
            raise ValueError(f"SET_VIBRATION needs {N_BELT_MOTORS} intensities")
        levels = None
        if type(self.intensities) is tuple:  # of ints in 0..255 (the driver's clipped pattern): bytes() as they are
            try:
                levels = bytes(self.intensities)
            except (TypeError, ValueError):
                pass
        if levels is None:
            levels = bytes(int(v) & 0xFF for v in self.intensities)
        return levels + (self.ttl_ms & 0xFFFF).to_bytes(2, "little")

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> SetVibration:
        return cls(seq, tuple(payload[:8]), int.from_bytes(payload[8:10], "little"))

    @property
    def effective_ttl_ms(self) -> int:
        """The time-to-live the board applies: 0 means 500 ms."""
        return self.ttl_ms if self.ttl_ms else TTL_ZERO_MEANS_MS


@dataclass(frozen=True, slots=True)
class Ack(Frame):
    """Board -> host: u8 seq of the frame the board acted on."""

    TYPE: ClassVar[FrameType] = FrameType.ACK
    PAYLOAD_LEN: ClassVar[int | None] = 1
    acked_seq: int = 0

    def payload(self) -> bytes:
        return bytes((self.acked_seq & 0xFF,))

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> Ack:
        return cls(seq, payload[0])


@dataclass(frozen=True, slots=True)
class ErrorFrame(Frame):
    """Board -> host: u8 code (:class:`ErrorCode`), u8 seq of the offending frame."""

    TYPE: ClassVar[FrameType] = FrameType.ERROR
    PAYLOAD_LEN: ClassVar[int | None] = 2
    code: int = 0
    offending_seq: int = 0

    def payload(self) -> bytes:
        return bytes((self.code & 0xFF, self.offending_seq & 0xFF))

    @classmethod
    def from_payload(cls, seq: int, payload: bytes) -> ErrorFrame:
        return cls(seq, payload[0], payload[1])


FRAME_CLASSES: dict[int, type[Frame]] = {
    cls.TYPE: cls for cls in (GetInfo, SetRate, Start, Stop, Sample, Info, SetVibration, Ack, ErrorFrame)
}
HOST_TO_BOARD: frozenset[int] = frozenset(
    {FrameType.GET_INFO, FrameType.SET_RATE, FrameType.START, FrameType.STOP, FrameType.SET_VIBRATION}
)
BOARD_TO_HOST: frozenset[int] = frozenset({FrameType.SAMPLE, FrameType.INFO, FrameType.ACK, FrameType.ERROR})
FSR16_ACCEPTS: frozenset[int] = frozenset({FrameType.GET_INFO, FrameType.SET_RATE, FrameType.START, FrameType.STOP})
"""Types the FSR16 board acts on (SET_VIBRATION is VIB8-only: unknown type there)."""
VIB8_ACCEPTS: frozenset[int] = frozenset({FrameType.GET_INFO, FrameType.START, FrameType.STOP, FrameType.SET_VIBRATION})
"""Types the VIB8 board acts on (SET_RATE is FSR16-only: unknown type there)."""


# --- frame build / parse -----------------------------------------------------------------------


def encode_raw(frame_type: int, seq: int, payload: bytes = b"") -> bytes:
    """Build the wire bytes of one frame: COBS(type | seq | payload | crc16 LE) + 0x00."""
    body = bytes((frame_type & 0xFF, seq & 0xFF)) + payload
    crc = _crc_hqx(body, CRC16_INIT)
    body += bytes((crc & 0xFF, crc >> 8))  # little-endian
    return cobs_encode(body) + b"\x00"


def encode_frame(frame: Frame) -> bytes:
    """Wire bytes (COBS-encoded, with the 0x00 delimiter) of a typed frame."""
    return encode_raw(frame.TYPE, frame.seq, frame.payload())


def parse_frame(body: bytes, accept: Iterable[int] | None = None) -> Frame:
    """Typed frame from a *decoded* (un-COBSed) body. Raises :class:`FrameError` with the reason.

    ``accept`` limits the known types (default: every type of boards.md); others are unknown.
    """
    n = len(body)
    if n > MAX_DECODED_LEN:
        raise FrameError(DropReason.TOO_LONG, f"{n} bytes > {MAX_DECODED_LEN}", body[1])
    if n < 4:
        raise FrameError(DropReason.SHORT, f"{n} bytes < 4", body[1] if n >= 2 else None)
    seq = body[1]
    if crc16(body[:-2]) != (body[-2] | (body[-1] << 8)):
        raise FrameError(DropReason.CRC, "CRC mismatch", seq)
    frame_type = body[0]
    cls = FRAME_CLASSES.get(frame_type)
    if cls is None or (accept is not None and frame_type not in accept):
        raise FrameError(DropReason.UNKNOWN_TYPE, f"type 0x{frame_type:02X}", seq)
    payload = body[2:-2]
    want = cls.PAYLOAD_LEN
    if len(payload) != want if want is not None else len(payload) > INFO_MAX_LEN:
        raise FrameError(DropReason.BAD_LENGTH, f"{cls.__name__} payload of {len(payload)} bytes", seq)
    return cls.from_payload(seq, payload)


def decode_frame(encoded: bytes, accept: Iterable[int] | None = None) -> Frame:
    """Typed frame from one COBS-encoded frame (with or without its trailing 0x00)."""
    if encoded.endswith(b"\x00"):
        encoded = encoded[:-1]
    if len(encoded) > MAX_ENCODED_LEN:
        raise FrameError(DropReason.TOO_LONG, f"{len(encoded)} encoded bytes")
    try:
        body = cobs_decode(encoded)
    except CobsError as exc:
        raise FrameError(DropReason.COBS, str(exc)) from None
    return parse_frame(body, accept)


# --- streaming decoder -------------------------------------------------------------------------


class StreamDecoder:
    """Frames out of a byte stream cut anywhere; resynchronises at the next 0x00.

    ``feed(chunk)`` returns the intact frames completed by ``chunk``, oldest first. Counters:

    * ``ok``: frames decoded and accepted;
    * ``dropped``: per :class:`DropReason`, frames damaged or invalid (``dropped_total`` sums them);
    * ``lost``: frames missing from the sender's ``seq`` sequence (boards.md: a gap in seq counts as
      lost). A dropped frame also leaves a gap, so ``lost`` includes frames that were dropped.

    ``accept`` limits the known types (e.g. :data:`BOARD_TO_HOST` on the host side). ``on_drop``
    (optional) is called with each :class:`FrameError`: boards use it to answer with ERROR.
    Empty frames (two delimiters in a row) are padding and are ignored.
    """

    def __init__(
        self,
        accept: Iterable[int] | None = None,
        on_drop: Callable[[FrameError], None] | None = None,
    ) -> None:
        self.accept: frozenset[int] | None = frozenset(accept) if accept is not None else None
        self.on_drop = on_drop
        self._buf = b""
        self._overflow = False  # inside a run longer than a frame: skip to the next 0x00
        self._expect_seq: int | None = None
        self.ok = 0
        self.lost = 0
        self.dropped: dict[str, int] = dict.fromkeys(DropReason.ALL, 0)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def resync(self) -> None:
        """Forget the partial frame and the expected seq (new connection); counters are kept."""
        self._buf = b""
        self._overflow = False
        self._expect_seq = None

    def _drop(self, err: FrameError) -> None:
        self.dropped[err.reason] += 1
        if self.on_drop is not None:
            self.on_drop(err)

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Frame]:
        chunk = bytes(chunk)
        if 0 not in chunk:
            # no delimiter: just accumulate (cheaply detect a run longer than any frame)
            if not self._overflow:
                self._buf += chunk
                if len(self._buf) > MAX_ENCODED_LEN:
                    self._buf = b""
                    self._overflow = True
                    self._drop(FrameError(DropReason.TOO_LONG, f"more than {MAX_ENCODED_LEN} bytes without 0x00"))
            return []
        pieces = (self._buf + chunk).split(b"\x00") if self._buf else chunk.split(b"\x00")
        tail = pieces.pop()
        if self._overflow:  # the first piece is the end of the over-long run: already counted
            pieces[0] = b""
            self._overflow = False
        out: list[Frame] = []
        accept = self.accept
        for piece in pieces:
            if not piece:
                continue
            try:
                frame = decode_frame(piece, accept)
            except FrameError as err:
                self._drop(err)
                continue
            # boards.md: a gap in seq counts as lost frames
            if self._expect_seq is not None and frame.seq != self._expect_seq:
                self.lost += (frame.seq - self._expect_seq) % SEQ_MOD
            self._expect_seq = (frame.seq + 1) % SEQ_MOD
            self.ok += 1
            out.append(frame)
        if len(tail) > MAX_ENCODED_LEN:
            self._drop(FrameError(DropReason.TOO_LONG, f"more than {MAX_ENCODED_LEN} bytes without 0x00"))
            tail = b""
            self._overflow = True
        self._buf = tail
        return out

    def counts(self) -> dict[str, int]:
        """``ok``, ``lost``, ``dropped`` (total) and ``dropped_<reason>`` for each reason."""
        out = {"ok": self.ok, "lost": self.lost, "dropped": self.dropped_total}
        for reason, n in self.dropped.items():
            out[f"dropped_{reason}"] = n
        return out
