"""YDLIDAR G4 protocol codec: pure bytes <-> values, no I/O.

Section numbers (§) refer to ``shared/protocols/g4.md`` (from the G4 development manual and the
YDLidar-SDK communication protocol).

* Commands (§2) are two bytes ``A5 <cmd>``: :func:`command`.
* Answers (§3) start with ``A5 5A`` + a 32-bit LE word (low 30 bits = content length, top 2 bits =
  mode: 0 single, 1 continuous) + a type byte: :func:`encode_header`, :class:`AnswerParser`,
  :func:`decode_device_info`, :func:`decode_health`, :func:`decode_frequency`.
* Scan packets (§4): :func:`encode_packets` (vectorised, for the emulator and tests),
  :class:`G4PacketFramer` (arbitrary chunks -> validated packets, vectorised with numpy),
  :func:`packet_angles` (first- and second-level angle correction) and :class:`G4ScanDecoder`
  (packets -> revolutions split at the zero packet).
* :func:`revolution_to_ranges` turns a revolution into the uniform counter-clockwise angle grid of
  ``msgs.LaserScan`` (:func:`scan_grid`), with the REP 117 invalid-value convention.

Angle grid and binning (shared by the real driver and ``sim.py``)
-----------------------------------------------------------------
``n_bins`` bins cover one turn counter-clockwise from ``angle_min_rad = -pi`` (behind the scanner)
with ``angle_increment_rad = 2 pi / n_bins``; bin ``i`` is centred on ``-pi + i * 2 pi / n_bins``.
The default of 720 bins (0.5 deg) is chosen coarser than the G4's sample spacing at every allowed
scan frequency at 9 kHz (360 deg * f / 9000 = 0.20 deg at 5 Hz .. 0.48 deg at 12 Hz), so no bin is
left empty by the sampling itself (only by lost packets or large second-level corrections at depth
edges). When two or more samples fall into one bin, **the nearest return wins**, in this order:
``-inf`` (a detection closer than ``range_min_m``), then the smallest finite range, then ``+inf``
(beyond ``range_max_m``), then ``nan`` (invalid, distance 0 on the G4). A bin no sample fell into
is ``nan``. The nearest-return rule is conservative for obstacle avoidance and is what a ray caster
reports for a bin.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from pacavatar.devices.lidar import _g4_kernels as _k
from pacavatar.devices.lidar._g4_kernels import (
    KEY_EMPTY,
    KEY_NAN,
    KEY_POS_INF,
    bin_revolution,
    decode_revolutions,
    frame_packets,
    sample_angles,
)

__all__ = [
    "ANSWER_SYNC",
    "CMD",
    "FREQ_STEP_CMDS",
    "HEADER_LEN",
    "MODE_CONTINUOUS",
    "MODE_SINGLE",
    "MAX_SAMPLES_PER_PACKET",
    "PACKET_HEADER_LEN",
    "PH_WORD",
    "RANGING_CODES_HZ",
    "SCAN_START_HEADER",
    "TYPE_HEALTH",
    "TYPE_INFO",
    "SECOND_LEVEL_TABLE_DEG",
    "TYPE_MEASUREMENT",
    "AnswerHeader",
    "AnswerParser",
    "DeviceInfo",
    "G4PacketFramer",
    "G4Revolution",
    "G4ScanDecoder",
    "Health",
    "PacketBatch",
    "command",
    "decode_device_info",
    "decode_frequency",
    "decode_health",
    "encode_angle",
    "encode_answer",
    "encode_device_info",
    "encode_frequency",
    "encode_header",
    "encode_health",
    "encode_packets",
    "packet_angles",
    "bin_ranges",
    "classify_ranges",
    "revolution_to_ranges",
    "scan_grid",
    "second_level_correction_deg",
]

# --------------------------------------------------------------------------------------------
# §2 commands
# --------------------------------------------------------------------------------------------
SYNC = 0xA5
"""First byte of every command and of every answer header."""

CMD: dict[str, int] = {
    "start_scan": 0x60,
    "force_scan": 0x61,  # SDK
    "stop": 0x65,
    "force_stop": 0x00,  # SDK sends A5 00 then A5 65
    "device_info": 0x90,
    "health": 0x91,  # Manual; PyLidar3
    "health_sdk": 0x92,  # YDLidar-SDK LIDAR_CMD_GET_DEVICE_HEALTH
    "low_power_on": 0x01,
    "low_power_off": 0x02,
    "low_power_state": 0x05,
    "freq_up_0_1": 0x09,
    "freq_down_0_1": 0x0A,
    "freq_up_1": 0x0B,
    "freq_down_1": 0x0C,
    "get_freq": 0x0D,
    "const_freq_on": 0x0E,
    "const_freq_off": 0x0F,
    "set_ranging_freq": 0xD0,
    "get_ranging_freq": 0xD1,
    "soft_restart": 0x40,
    "reset": 0x80,
}
"""§2 command codes by name."""

FREQ_STEP_CMDS: dict[int, int] = {0x09: +10, 0x0A: -10, 0x0B: +100, 0x0C: -100}
"""Scan-frequency step commands -> step in 0.01 Hz (§2: +0.1 / -0.1 / +1 / -1 Hz)."""

RANGING_CODES_HZ: dict[int, int] = {0: 4000, 1: 8000, 2: 9000}
"""§2 D0/D1 ranging-frequency code -> sample rate in Hz."""


def command(cmd: int | str) -> bytes:
    """The two bytes ``A5 <cmd>`` of a §2 command (by code or by name in :data:`CMD`)."""
    code = CMD[cmd] if isinstance(cmd, str) else int(cmd)
    if not 0 <= code <= 0xFF:
        raise ValueError(f"G4 command code out of range: {code}")
    return bytes((SYNC, code))


# --------------------------------------------------------------------------------------------
# §3 answer header and answers
# --------------------------------------------------------------------------------------------
ANSWER_SYNC = b"\xa5\x5a"
HEADER_LEN = 7
TYPE_MEASUREMENT = 0x81
TYPE_INFO = 0x04  # device info and single values (frequency, low power...)
TYPE_HEALTH = 0x06
MODE_SINGLE = 0
MODE_CONTINUOUS = 1
MAX_ANSWER_LEN = 64
"""No §2 answer is longer than 20 bytes; a header claiming more is taken as line noise."""


@dataclass(frozen=True, slots=True)
class AnswerHeader:
    """§3: content length (30 bits), mode (2 bits: 0 single, 1 continuous), type byte."""

    length: int
    mode: int
    type: int


def encode_header(length: int, mode: int, type_: int) -> bytes:
    """``A5 5A`` + LE uint32 (length | mode << 30) + type (§3)."""
    if not 0 <= length < (1 << 30) or mode not in (0, 1, 2, 3):
        raise ValueError(f"bad G4 answer header length={length} mode={mode}")
    return ANSWER_SYNC + struct.pack("<IB", length | (mode << 30), type_)


SCAN_START_HEADER = encode_header(5, MODE_CONTINUOUS, TYPE_MEASUREMENT)
"""The answer to A5 60: ``A5 5A 05 00 00 40 81`` (§2)."""


def encode_answer(type_: int, payload: bytes) -> bytes:
    """A single-mode answer: header + payload."""
    return encode_header(len(payload), MODE_SINGLE, type_) + payload


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Answer to A5 90 (§2): model code (G4 = 5), firmware major.minor, hardware, serial."""

    model: int
    firmware_major: int
    firmware_minor: int
    hardware: int
    serial: str

    @property
    def firmware(self) -> str:
        return f"{self.firmware_major}.{self.firmware_minor}"


def encode_device_info(info: DeviceInfo) -> bytes:
    """Header ``A5 5A 14 00 00 00 04`` + model(1) + firmware(2: low = major, high = minor) +
    hardware(1) + serial(16, one digit 0..9 per byte as the SDK prints it)."""
    digits = info.serial.rjust(16, "0")[:16]
    if not digits.isdigit():
        raise ValueError(f"G4 serial must be 16 decimal digits, got {info.serial!r}")
    payload = bytes((info.model, info.firmware_major, info.firmware_minor, info.hardware))
    payload += bytes(int(c) for c in digits)
    return encode_answer(TYPE_INFO, payload)


def decode_device_info(payload: bytes) -> DeviceInfo:
    """Decode the 20 content bytes of the A5 90 answer."""
    if len(payload) != 20:
        raise ValueError(f"G4 device info has 20 bytes, got {len(payload)}")
    serial_bytes = payload[4:20]
    if all(b <= 9 for b in serial_bytes):
        serial = "".join(str(b) for b in serial_bytes)
    else:  # not the digit-per-byte form: show it as hex rather than guess
        serial = serial_bytes.hex()
    return DeviceInfo(
        model=payload[0],
        firmware_major=payload[1],
        firmware_minor=payload[2],
        hardware=payload[3],
        serial=serial,
    )


@dataclass(frozen=True, slots=True)
class Health:
    """Answer to A5 91 / A5 92 (§2): status 0 ok, 1 warning, 2 error, and a 16-bit error code."""

    status: int
    error_code: int

    @property
    def status_name(self) -> str:
        return {0: "ok", 1: "warning", 2: "error"}.get(self.status, f"unknown({self.status})")


def encode_health(health: Health) -> bytes:
    """Header ``A5 5A 03 00 00 00 06`` + status(1) + error code(2, LE)."""
    return encode_answer(TYPE_HEALTH, struct.pack("<BH", health.status, health.error_code))


def decode_health(payload: bytes) -> Health:
    if len(payload) != 3:
        raise ValueError(f"G4 health has 3 bytes, got {len(payload)}")
    status, code = struct.unpack("<BH", payload)
    return Health(status=status, error_code=code)


def encode_frequency(freq_centihz: int) -> bytes:
    """Header ``A5 5A 04 00 00 00 04`` + uint32 LE = frequency x 100 (§2, answers to 09..0D)."""
    return encode_answer(TYPE_INFO, struct.pack("<I", freq_centihz))


def decode_frequency(payload: bytes) -> float:
    """Scan frequency in Hz from the 4 content bytes of a 09..0D answer."""
    if len(payload) != 4:
        raise ValueError(f"G4 frequency answer has 4 bytes, got {len(payload)}")
    return struct.unpack("<I", payload)[0] / 100.0


class AnswerParser:
    """Incremental parser of §3 answers in a byte stream with possible leftover scan data.

    Hunts ``A5 5A``; a header claiming more than :data:`MAX_ANSWER_LEN` content bytes in single
    mode is taken as noise and one byte is skipped. A continuous-mode header (the scan start) is
    returned with an empty payload and everything after it is left in :attr:`rest` for the scan
    decoder.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.bytes_skipped = 0

    def feed(self, data: bytes) -> None:
        self._buf += data

    @property
    def rest(self) -> bytes:
        """Bytes not consumed yet."""
        return bytes(self._buf)

    def clear(self) -> None:
        self._buf.clear()

    def next_answer(self) -> tuple[AnswerHeader, bytes] | None:
        """The next complete answer, or None if more bytes are needed."""
        buf = self._buf
        while True:
            i = buf.find(ANSWER_SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == b"\xa5" else 0
                self.bytes_skipped += len(buf) - keep
                del buf[: len(buf) - keep]
                return None
            if i:
                self.bytes_skipped += i
                del buf[:i]
            if len(buf) < HEADER_LEN:
                return None
            (word,) = struct.unpack_from("<I", buf, 2)
            header = AnswerHeader(length=word & 0x3FFFFFFF, mode=word >> 30, type=buf[6])
            if header.mode == MODE_CONTINUOUS:
                del buf[:HEADER_LEN]
                return header, b""
            if header.length > MAX_ANSWER_LEN:
                self.bytes_skipped += 1
                del buf[:1]
                continue
            end = HEADER_LEN + header.length
            if len(buf) < end:
                return None
            payload = bytes(buf[HEADER_LEN:end])
            del buf[:end]
            return header, payload


# --------------------------------------------------------------------------------------------
# §4 scan packets
# --------------------------------------------------------------------------------------------
PH_WORD = 0x55AA
"""Packet header as a LE word (wire bytes ``AA 55``)."""
PACKET_HEADER_LEN = 10
"""PH(2) + CT(1) + LSN(1) + FSA(2) + LSA(2) + CS(2)."""
MAX_SAMPLES_PER_PACKET = 80
"""§1: G4 sends up to 80 samples per packet (SDK ``TRI_PACKMAXNODES``)."""

_EMPTY_U8 = np.zeros(0, np.uint8)
_EMPTY_U16 = np.zeros(0, np.uint16)


@dataclass(frozen=True, slots=True)
class PacketBatch:
    """Validated packets of one :meth:`G4PacketFramer.feed` call, as parallel arrays.

    Packet ``j`` has header fields ``ct[j]``, ``lsn[j]``, ``fsa[j]``, ``lsa[j]`` (raw words) and
    samples ``samples[offsets[j]:offsets[j + 1]]`` (raw: distance = S / 4 mm); its ``AA 55`` is at
    byte ``pos[j]`` of the stream fed to the framer.
    """

    ct: np.ndarray  # (m,) uint8
    lsn: np.ndarray  # (m,) uint8
    fsa: np.ndarray  # (m,) uint16
    lsa: np.ndarray  # (m,) uint16
    samples: np.ndarray  # (sum lsn,) uint16
    offsets: np.ndarray  # (m + 1,) int64
    pos: np.ndarray  # (m,) int64

    def __len__(self) -> int:
        return len(self.ct)

    @staticmethod
    def empty() -> PacketBatch:
        return PacketBatch(
            _EMPTY_U8, _EMPTY_U8, _EMPTY_U16, _EMPTY_U16, _EMPTY_U16, np.zeros(1, np.int64), np.zeros(0, np.int64)
        )

    def packet(self, j: int) -> tuple[int, int, int, tuple[int, ...]]:
        """``(ct, fsa, lsa, samples)`` of packet ``j`` (for tests and logs)."""
        s = self.samples[self.offsets[j] : self.offsets[j + 1]]
        return int(self.ct[j]), int(self.fsa[j]), int(self.lsa[j]), tuple(int(v) for v in s)


def encode_angle(angle_deg: np.ndarray | float) -> np.ndarray:
    """§4 FSA/LSA word: bits 15:1 = angle x 64 (angle in [0, 360) deg), bit 0 = check bit 1."""
    q = np.round(np.asarray(angle_deg, np.float64) * 64.0).astype(np.int64) % (360 * 64)
    return ((q << 1) | 1).astype(np.uint16)


def encode_packets(
    ct: np.ndarray,
    fsa: np.ndarray,
    lsa: np.ndarray,
    samples: np.ndarray,
    lsn: np.ndarray,
) -> bytes:
    """Encode packets to wire bytes, all at once (vectorised).

    ``ct`` (m,) CT bytes, ``fsa``/``lsa`` (m,) raw angle words (see :func:`encode_angle`),
    ``lsn`` (m,) sample counts (1..80), ``samples`` (sum lsn,) raw uint16 sample words. The checksum
    is computed per §4 as the XOR of PH, FSA, S1..Sn, (LSN << 8 | CT) and LSA.
    """
    ct = np.asarray(ct, np.uint16)
    lsn = np.asarray(lsn, np.int64)
    fsa = np.asarray(fsa, np.uint16)
    lsa = np.asarray(lsa, np.uint16)
    samples = np.asarray(samples, np.uint16)
    m = len(lsn)
    if m == 0:
        return b""
    if lsn.min() < 1 or lsn.max() > MAX_SAMPLES_PER_PACKET or int(lsn.sum()) != len(samples):
        raise ValueError("G4 packets need 1..80 samples each and sum(lsn) == len(samples)")
    ctlsn = ct | (lsn.astype(np.uint16) << 8)
    sample_off = np.zeros(m + 1, np.int64)
    np.cumsum(lsn, out=sample_off[1:])
    # XOR of each packet's samples: reduceat over the (non-empty) runs.
    s_xor = np.bitwise_xor.reduceat(samples, sample_off[:-1])
    cs = np.uint16(PH_WORD) ^ fsa ^ lsa ^ ctlsn ^ s_xor
    # Word layout: 5 header words then lsn sample words per packet.
    word_off = sample_off[:-1] + 5 * np.arange(m)
    words = np.empty(int(sample_off[-1]) + 5 * m, np.uint16)
    words[word_off] = PH_WORD
    words[word_off + 1] = ctlsn
    words[word_off + 2] = fsa
    words[word_off + 3] = lsa
    words[word_off + 4] = cs
    pkt_of_sample = np.repeat(np.arange(m), lsn)
    words[np.arange(len(samples)) + 5 * (pkt_of_sample + 1)] = samples
    return words.astype("<u2").tobytes()


class G4PacketFramer:
    """Frame §4 scan packets out of arbitrary byte chunks (one compiled pass per call).

    Equivalent to the byte-by-byte reference decoder of §5 with the one change the checklist asks
    for: hunt ``AA 55``; reject the header if LSN > 80 (or 0) or a check bit of FSA/LSA is 0; wait
    for 10 + 2 LSN bytes; verify the XOR; **on any failure skip one byte** (so a false header, e.g.
    a sample equal to 0x55AA, never costs the real packet behind it).

    Per call, one left-to-right pass of a numba kernel over the buffer
    (``_g4_kernels.frame_packets``: a 10 ms read's few hundred bytes cost microseconds; the numpy
    version before it spent most of its time in the fixed cost of ~20 array operations). A candidate
    inside an accepted packet is data, not a header. Like any XOR-checked protocol, a false header
    whose claimed span happens to XOR to its CS word (odds about 2^-18 per false header with valid
    check bits; higher for periodic data) is accepted and hides the real packets inside it.
    Counters only grow: ``packets_ok``, ``packets_dropped`` (checksum failures),
    ``headers_rejected`` (LSN/check-bit failures), ``bytes_skipped`` (bytes outside any packet), ``bytes_in``.
    """

    def __init__(self) -> None:
        self._buf = b""
        self._base = 0  # stream offset of self._buf[0]
        self.packets_ok = 0
        self.packets_dropped = 0
        self.headers_rejected = 0
        self.bytes_skipped = 0
        self.bytes_in = 0

    def stats(self) -> dict[str, int]:
        return {
            "packets_ok": self.packets_ok,
            "packets_dropped": self.packets_dropped,
            "headers_rejected": self.headers_rejected,
            "bytes_skipped": self.bytes_skipped,
            "bytes_in": self.bytes_in,
        }

    @property
    def pending_bytes(self) -> int:
        """Bytes kept for the next call (an incomplete packet or header)."""
        return len(self._buf)

    @property
    def pending(self) -> bytes:
        """The bytes kept for the next call themselves (immutable, so not a copy)."""
        return self._buf

    def reset(self) -> None:
        """Forget buffered bytes (counters are kept)."""
        self._base += len(self._buf)
        self._buf = b""

    def feed(self, data: bytes, final: bool = False) -> PacketBatch:
        """Frame the packets completed by ``data``. ``final=True`` marks the end of the stream:
        incomplete candidates are then rejected so the intact packets behind them come out."""
        self.bytes_in += len(data)
        buf = self._buf + bytes(data) if self._buf else bytes(data)
        batch, consumed = self._frame(buf, final)
        self._base += consumed
        buf = buf[consumed:]
        if final:
            self.bytes_skipped += len(buf)
            self._base += len(buf)
            buf = b""
        self._buf = buf
        return batch

    def _frame(self, buf: bytes, final: bool) -> tuple[PacketBatch, int]:
        """One pass over the buffer (``_g4_kernels.frame_packets``). Returns (packets, bytes consumed)."""
        n = len(buf)
        if n < 2:
            return PacketBatch.empty(), 0
        m, pos, ct, lsn, fsa, lsa, samples, ns, consumed, dropped, rejected = frame_packets(
            np.frombuffer(buf, np.uint8), final
        )
        self.packets_dropped += dropped
        self.headers_rejected += rejected
        self.packets_ok += m
        lsn = lsn[:m]
        self.bytes_skipped += consumed - (PACKET_HEADER_LEN * m + 2 * ns)
        if m == 0:
            return PacketBatch.empty(), consumed
        offsets = np.zeros(m + 1, np.int64)
        np.cumsum(lsn, out=offsets[1:])
        batch = PacketBatch(
            ct=ct[:m],
            lsn=lsn,
            fsa=fsa[:m],
            lsa=lsa[:m],
            samples=samples[:ns],
            offsets=offsets,
            pos=pos[:m] + self._base,
        )
        return batch, consumed


# --------------------------------------------------------------------------------------------
# §4 angles
# --------------------------------------------------------------------------------------------
TRI_K_MM = 21.8
"""§4 second-level correction constant (triangulation baseline term), mm."""
TRI_D0_MM = 155.3
"""§4 second-level correction: distance of zero correction, mm."""


def second_level_correction_deg(distance_mm: np.ndarray | float) -> np.ndarray:
    """§4 second level: atan(21.8 (155.3 - D) / (155.3 D)) in degrees for D > 0, else 0."""
    d = np.asarray(distance_mm, np.float64)
    valid = d > 0
    d_safe = np.where(valid, d, TRI_D0_MM)
    corr = np.degrees(np.arctan(TRI_K_MM * (TRI_D0_MM - d_safe) / (TRI_D0_MM * d_safe)))
    return np.where(valid, corr, 0.0)


SECOND_LEVEL_TABLE_DEG = second_level_correction_deg(np.arange(1 << 16) / 4.0)
"""§4 second-level correction for every possible 16-bit sample word (D = S / 4 mm): the same
formula, evaluated once, so decoding a sample's correction is a table look-up."""


def packet_angles(batch: PacketBatch) -> tuple[np.ndarray, np.ndarray]:
    """Angles (deg, clockwise, [0, 360)) and distances (mm) of every sample in ``batch``.

    First level (§4): A_FSA = (FSA >> 1) / 64, A_LSA likewise, diff = A_LSA - A_FSA (+360 if
    negative), A_i = A_FSA + diff * i / (LSN - 1). Second level (§4, triangulation): A_i +=
    atan(21.8 (155.3 - D_i) / (155.3 D_i)) for D_i > 0. Then wrap into [0, 360).
    """
    angles, distance_mm, needs_mod = sample_angles(
        batch.fsa, batch.lsa, batch.lsn, batch.offsets, batch.samples, SECOND_LEVEL_TABLE_DEG
    )
    if needs_mod:  # only for crafted packets (diff near 360 deg)
        angles = np.mod(angles, 360.0)
    return angles, distance_mm


@dataclass(frozen=True, slots=True)
class G4Revolution:
    """One revolution: samples from one zero packet up to (not including) the next.

    ``angles_deg`` are the device's clockwise angles after both corrections, ``distances_mm`` the
    raw distances (0 = invalid). ``scan_frequency_hz`` is CT bits 7:1 / 10 of the zero packet that
    closed the revolution (§4: the real-time frequency of the previous frame), 0 if unknown.
    ``end_byte`` is the stream offset (bytes fed to the decoder) just past the closing zero packet.
    """

    angles_deg: np.ndarray  # (n,) float64
    distances_mm: np.ndarray  # (n,) float64
    scan_frequency_hz: float
    n_packets: int
    end_byte: int = 0


class G4ScanDecoder:
    """Bytes -> revolutions: framing as :class:`G4PacketFramer`, angles as :func:`packet_angles`
    and splitting at the zero packet (CT bit 0), fused into one compiled pass per framing
    (``_g4_kernels.decode_revolutions``) with all state in arrays: no per-packet Python object,
    one :class:`G4Revolution` per completed revolution. The same revolutions, bit for bit, and
    the same counters as framing with a :class:`G4PacketFramer` batch by batch and splitting
    the batches in Python (tests/devices/lidar/test_g4_fused.py).

    Samples before the first zero packet belong to no complete revolution and are discarded
    (``partial_revolutions``); an open revolution that reaches ``max_revolution_samples`` without a
    zero packet is dropped (§5: the SDK drops data after 2 s without a zero packet; 18 000 samples
    is 2 s at 9 kHz), counted in ``revolutions_dropped``.

    ``lazy=True`` (the default) frames bytes only once a revolution can be complete: after the
    first revolution, bytes are held until ``lazy_fraction`` of the previous revolution's byte
    length has arrived since it ended (or ``lazy_max_bytes`` are held), and then only when a
    complete zero-packet candidate is there. A driver reading every 10 ms then frames about once
    per revolution on ~3 KB instead of every read on ~200 bytes, and no revolution comes out
    later: framing resumes on every call before the zero packet can arrive (revolution lengths
    vary by a few packet headers, ~1 %). Only a revolution more than 10 % shorter than the one
    before (lost packets) comes out late, by the time of the missing bytes. Packet counters lag
    by at most the hold; :meth:`flush` frames everything held.
    """

    def __init__(
        self,
        max_revolution_samples: int = 18_000,
        lazy: bool = True,
        lazy_fraction: float = 0.9,
        lazy_max_bytes: int = 65_536,
    ) -> None:
        self.lazy = lazy
        self.lazy_fraction = lazy_fraction
        self.lazy_max_bytes = lazy_max_bytes
        self._held = bytearray()
        self.bytes_fed = 0
        self._st = np.zeros(_k.ST_SIZE, np.int64)
        self._st[_k.ST_MAX_REV_SAMPLES] = max_revolution_samples
        self._open = np.empty((2, max_revolution_samples))
        self._carry = np.empty(0, np.uint8)
        self._scratch = np.empty((2, 0))
        self._pk = np.empty((4, 0), np.int64)
        self._out = np.empty((2, 0))
        self._revs = np.empty((0, 5), np.int64)
        self._last_end_byte = -1  # Python copies of two slots of _st, for the lazy gate
        self._rev_bytes = 0
        self.reset()

    @property
    def max_revolution_samples(self) -> int:
        return int(self._st[_k.ST_MAX_REV_SAMPLES])

    @property
    def revolutions(self) -> int:
        return int(self._st[_k.ST_REVOLUTIONS])

    @property
    def revolutions_dropped(self) -> int:
        return int(self._st[_k.ST_REVOLUTIONS_DROPPED])

    @property
    def partial_revolutions(self) -> int:
        return int(self._st[_k.ST_PARTIAL_REVOLUTIONS])

    @property
    def samples_ok(self) -> int:
        return int(self._st[_k.ST_SAMPLES_OK])

    @property
    def pending_bytes(self) -> int:
        """Bytes not framed yet: an incomplete packet or header, then the lazy mode's hold."""
        return int(self._st[_k.ST_PENDING]) + len(self._held)

    def stats(self) -> dict[str, int]:
        """The framer's counters (as :meth:`G4PacketFramer.stats`) and the revolution counters."""
        st = self._st.tolist()
        return {
            "packets_ok": st[_k.ST_PACKETS_OK],
            "packets_dropped": st[_k.ST_PACKETS_DROPPED],
            "headers_rejected": st[_k.ST_HEADERS_REJECTED],
            "bytes_skipped": st[_k.ST_BYTES_SKIPPED],
            "bytes_in": st[_k.ST_BYTES_IN],
            "revolutions": st[_k.ST_REVOLUTIONS],
            "revolutions_dropped": st[_k.ST_REVOLUTIONS_DROPPED],
            "partial_revolutions": st[_k.ST_PARTIAL_REVOLUTIONS],
            "samples_ok": st[_k.ST_SAMPLES_OK],
        }

    def reset(self) -> None:
        """Forget buffered bytes and the open revolution (after a reconnect); counters stay."""
        st = self._st
        st[_k.ST_BASE] += st[_k.ST_PENDING]
        st[_k.ST_PENDING] = 0
        self._held.clear()
        st[_k.ST_LAST_END_BYTE] = self._last_end_byte = -1
        st[_k.ST_REV_BYTES] = self._rev_bytes = 0
        st[_k.ST_OPEN] = st[_k.ST_N_OPEN] = st[_k.ST_PACKETS_OPEN] = 0

    def flush(self) -> list[G4Revolution]:
        """Frame the bytes held by the lazy mode now."""
        data = bytes(self._held)
        self._held.clear()
        return self._decode(data, False) or []

    def feed(self, data: bytes) -> list[G4Revolution]:
        """Decode ``data``; return the revolutions it completed, oldest first."""
        self.bytes_fed += len(data)
        if self.lazy and self._rev_bytes:
            held = self._held
            held += data
            if len(held) >= self.lazy_max_bytes:
                revs = self._decode(bytes(held), False)
            elif self.bytes_fed - self._last_end_byte < self.lazy_fraction * self._rev_bytes:
                return []
            else:
                # Only a zero packet completes a revolution: until a complete candidate is there,
                # framing would return nothing (so the revolutions come out at the same read).
                revs = self._decode(bytes(held), True)
                if revs is None:
                    return []
            held.clear()
            return revs or []
        return self._decode(data, False) or []

    def _decode(self, data: bytes, gate: bool) -> list[G4Revolution] | None:
        """One fused framing of the kept bytes + ``data``: the revolutions completed, or None
        when ``gate`` found no complete zero-packet candidate (nothing framed)."""
        if type(data) is not bytes:  # one compiled specialisation: read-only bytes
            data = bytes(data)
        buf = np.frombuffer(data, np.uint8)
        args = (self._st, self._scratch, self._pk, self._open, self._out, self._revs, SECOND_LEVEL_TABLE_DEG)
        n_rev = decode_revolutions(buf, gate, self._carry, *args)
        if n_rev == _k.NEED_SPACE:
            self._grow(int(self._st[_k.ST_PENDING]) + len(data))
            args = (self._st, self._scratch, self._pk, self._open, self._out, self._revs, SECOND_LEVEL_TABLE_DEG)
            n_rev = decode_revolutions(buf, gate, self._carry, *args)
        if n_rev <= 0:
            return None if n_rev == _k.NO_ZERO_PACKET else []
        out, revs = self._out, self._revs[:n_rev].tolist()
        self._last_end_byte = revs[-1][4]
        self._rev_bytes = int(self._st[_k.ST_REV_BYTES])
        return [
            G4Revolution(
                angles_deg=out[0, w : w + n].copy(),
                distances_mm=out[1, w : w + n].copy(),
                scan_frequency_hz=float(ct >> 1) / 10.0,  # §4: SF = (CT >> 1) / 10
                n_packets=n_packets,
                end_byte=end_byte,
            )
            for w, n, ct, n_packets, end_byte in revs
        ]

    def _grow(self, n: int) -> None:
        """Buffers for a call over ``n`` bytes (kept + new), with room to spare."""
        n = max(2 * n, 4096)
        carry = np.empty(n, np.uint8)
        pend = int(self._st[_k.ST_PENDING])
        carry[:pend] = self._carry[:pend]
        self._carry = carry
        self._scratch = np.empty((2, n // 2 + 1))
        self._pk = np.empty((4, n // (PACKET_HEADER_LEN + 2) + 1), np.int64)
        self._revs = np.empty((n // (PACKET_HEADER_LEN + 2) + 1, 5), np.int64)
        self._out = np.empty((2, self.max_revolution_samples + n // 2 + 1))


# --------------------------------------------------------------------------------------------
# Revolution -> LaserScan ranges on the uniform CCW grid (see the module docstring)
# --------------------------------------------------------------------------------------------
def scan_grid(n_bins: int) -> tuple[float, float]:
    """``(angle_min_rad, angle_increment_rad)`` of the uniform counter-clockwise grid."""
    if n_bins < 4:
        raise ValueError(f"need at least 4 angle bins, got {n_bins}")
    return -math.pi, 2.0 * math.pi / n_bins


def classify_ranges(ranges_m: np.ndarray, range_min_m: float, range_max_m: float) -> np.ndarray:
    """REP 117: keep ``nan`` (invalid), ``+inf`` beyond ``range_max_m``, ``-inf`` below
    ``range_min_m`` (a detection too close to be measured); others unchanged (metres)."""
    r = np.asarray(ranges_m, np.float64)
    with np.errstate(invalid="ignore"):
        out = np.where(r > range_max_m, np.inf, r)
        out = np.where(out < range_min_m, -np.inf, out)
    return out


def _bin_keys(bins: np.ndarray, key: np.ndarray, n_bins: int) -> np.ndarray:
    """Smallest key per bin (preference: -1 = -inf < finite < +inf < nan < empty) -> ranges."""
    out = np.full(n_bins, KEY_EMPTY)
    np.minimum.at(out, bins, key)
    ranges = out.astype(np.float32)
    ranges[out >= KEY_NAN] = np.nan
    ranges[out == KEY_POS_INF] = np.inf
    ranges[out == -1.0] = -np.inf
    return ranges


def bin_ranges(angles_ccw_rad: np.ndarray, ranges_m: np.ndarray, n_bins: int) -> np.ndarray:
    """Bin classified ranges onto the :func:`scan_grid` (nearest return wins; empty bin = nan)."""
    angle_min, inc = scan_grid(n_bins)
    bins = np.rint((np.asarray(angles_ccw_rad, np.float64) - angle_min) / inc).astype(np.int64) % n_bins
    r = np.asarray(ranges_m, np.float64)
    key = np.where(np.isnan(r), KEY_NAN, np.where(r == np.inf, KEY_POS_INF, np.where(r == -np.inf, -1.0, r)))
    return _bin_keys(bins, key, n_bins)


def revolution_to_ranges(rev: G4Revolution, n_bins: int, range_min_m: float, range_max_m: float) -> np.ndarray:
    """Ranges (float32, metres, REP 117) of ``rev`` on the counter-clockwise grid.

    The G4 is clockwise positive (§1): the counter-clockwise bearing is -A, so with the grid of
    :func:`scan_grid` the bin of clockwise angle A (deg) is round((180 - A) * n / 360) mod n.
    Distance 0 (invalid) becomes ``nan``, beyond ``range_max_m`` ``+inf``, below ``range_min_m``
    ``-inf``; the nearest return wins a bin (:func:`bin_ranges`). One compiled pass
    (``_g4_kernels.bin_revolution``, the numpy arithmetic element by element).
    """
    angles = np.ascontiguousarray(rev.angles_deg, np.float64)
    dist = np.ascontiguousarray(rev.distances_mm, np.float64)
    return bin_revolution(angles, dist, int(n_bins), n_bins / 360.0, float(range_min_m), float(range_max_m))
