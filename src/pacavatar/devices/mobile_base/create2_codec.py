"""iRobot Create 2 Open Interface codec: opcode tables, command encoders, sensor packets, stream frames.

Pure: no I/O, no clocks. Facts are from the Create 2 OI specification (Aug 2016) as collected in
``shared/protocols/create2.md``; section numbers below (§n) refer to that file, page numbers
(p.n) to the iRobot PDF.

* :class:`Opcode` and :data:`COMMAND_DATA_BYTES`: every Create 2 opcode and its data-byte count (§3).
* ``encode_*``: one function per command, returning the exact bytes to send (two-byte values are
  int16 big-endian, §3/§4).
* :data:`PACKETS` / :data:`GROUPS`: every sensor packet 7-58 with size, signedness and units, and
  the groups 0-6, 100, 101, 106, 107 (§4).
* :class:`Create2Sensors`: the typed record one stream frame decodes into (``None`` for a packet
  that was not requested).
* :class:`StreamDecoder`: takes arbitrary byte chunks and yields the frames
  ``[19][N][id data...][checksum]`` (§5), resynchronising after corruption or stray ASCII text.
"""

from __future__ import annotations

import functools
import math
import re
import struct
import zlib
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

__all__ = [
    "BAUD_CODES",
    "COMMAND_DATA_BYTES",
    "Create2Sensors",
    "FRAME_HEADER",
    "FrameEncoder",
    "GROUPS",
    "MM_PER_COUNT",
    "MAX_PWM",
    "MAX_RADIUS_MM",
    "MAX_VELOCITY_MMPS",
    "Opcode",
    "PACKETS",
    "PacketSpec",
    "RADIUS_STRAIGHT",
    "RADIUS_TURN_CCW",
    "RADIUS_TURN_CW",
    "SENSOR_FIELDS",
    "StreamDecoder",
    "WHEEL_BASE_MM",
    "checksum",
    "clamp_pwm",
    "clamp_radius",
    "clamp_velocity",
    "command_length",
    "decode_data",
    "encode_baud",
    "encode_buttons",
    "encode_digit_leds_ascii",
    "encode_digit_leds_raw",
    "encode_drive",
    "encode_drive_direct",
    "encode_drive_pwm",
    "encode_drive_pwm_clamped",
    "encode_frame",
    "encode_leds",
    "encode_motors",
    "encode_pause_resume",
    "encode_play",
    "encode_pwm_motors",
    "encode_query_list",
    "encode_schedule",
    "encode_scheduling_leds",
    "encode_sensors",
    "encode_set_day_time",
    "encode_song",
    "encode_stream",
    "encode_values",
    "expand_ids",
    "frame_length",
    "packet_size",
    "stream_fits",
    "wrap_int16",
]


# ---------------------------------------------------------------------------------------------
# Opcodes (§3, Spec p.8-22 and the quick reference on p.33)
# ---------------------------------------------------------------------------------------------


class Opcode(IntEnum):
    """Create 2 OI opcodes (§3)."""

    RESET = 7
    START = 128
    BAUD = 129
    CONTROL = 130
    SAFE = 131
    FULL = 132
    POWER = 133
    SPOT = 134
    CLEAN = 135
    MAX = 136
    DRIVE = 137
    MOTORS = 138
    LEDS = 139
    SONG = 140
    PLAY = 141
    SENSORS = 142
    SEEK_DOCK = 143
    PWM_MOTORS = 144
    DRIVE_DIRECT = 145
    DRIVE_PWM = 146
    STREAM = 148
    QUERY_LIST = 149
    PAUSE_RESUME_STREAM = 150
    SCHEDULING_LEDS = 162
    DIGIT_LEDS_RAW = 163
    DIGIT_LEDS_ASCII = 164
    BUTTONS = 165
    SCHEDULE = 167
    SET_DAY_TIME = 168
    STOP = 173


COMMAND_DATA_BYTES: dict[int, int | None] = {
    Opcode.RESET: 0,
    Opcode.START: 0,
    Opcode.BAUD: 1,
    Opcode.CONTROL: 0,
    Opcode.SAFE: 0,
    Opcode.FULL: 0,
    Opcode.POWER: 0,
    Opcode.SPOT: 0,
    Opcode.CLEAN: 0,
    Opcode.MAX: 0,
    Opcode.DRIVE: 4,
    Opcode.MOTORS: 1,
    Opcode.LEDS: 3,
    Opcode.SONG: None,  # 2N + 2: [song][N][note, duration] x N
    Opcode.PLAY: 1,
    Opcode.SENSORS: 1,
    Opcode.SEEK_DOCK: 0,
    Opcode.PWM_MOTORS: 3,
    Opcode.DRIVE_DIRECT: 4,
    Opcode.DRIVE_PWM: 4,
    Opcode.STREAM: None,  # N + 1: [N][ids]
    Opcode.QUERY_LIST: None,  # N + 1: [N][ids]
    Opcode.PAUSE_RESUME_STREAM: 1,
    Opcode.SCHEDULING_LEDS: 2,
    Opcode.DIGIT_LEDS_RAW: 4,
    Opcode.DIGIT_LEDS_ASCII: 4,
    Opcode.BUTTONS: 1,
    Opcode.SCHEDULE: 15,
    Opcode.SET_DAY_TIME: 3,
    Opcode.STOP: 0,
}
"""Data bytes after each opcode; ``None`` where the count depends on a length byte (§3)."""


def command_length(buf: bytes | bytearray, start: int = 0) -> int | None:
    """Total length (opcode included) of the command at ``buf[start]``, or ``None`` if unknown yet.

    Returns ``None`` when the variable-length commands (Song, Stream, Query List) have not yet
    delivered their length byte. Raises ``KeyError`` for a byte that is not an opcode.
    """
    op = buf[start]
    n = COMMAND_DATA_BYTES[op]
    if n is not None:
        return 1 + n
    if len(buf) - start < 3 and op == Opcode.SONG:
        return None
    if len(buf) - start < 2:
        return None
    if op == Opcode.SONG:
        return 3 + 2 * buf[start + 2]  # [140][song][N] + N (note, duration) pairs
    return 2 + buf[start + 1]  # [148|149][N] + N ids


BAUD_CODES: dict[int, int] = {
    0: 300,
    1: 600,
    2: 1200,
    3: 2400,
    4: 4800,
    5: 9600,
    6: 14400,
    7: 19200,
    8: 28800,
    9: 38400,
    10: 57600,
    11: 115200,
}
"""Baud command codes (§1): ``[129][code]``."""

MAX_PWM = 255
MAX_VELOCITY_MMPS = 500
MAX_RADIUS_MM = 2000
RADIUS_STRAIGHT = 32767  # 0x7FFF (0x8000 = -32768 also means straight)
RADIUS_TURN_CW = -1
RADIUS_TURN_CCW = 1

WHEEL_BASE_MM = 235.0  # §6 (libcreate, pycreate2)
WHEEL_DIAMETER_MM = 72.0  # §6, Spec p.31
COUNTS_PER_REV = 508.8  # §6, Spec p.31
MM_PER_COUNT = math.pi * WHEEL_DIAMETER_MM / COUNTS_PER_REV  # = 0.44456 mm per count (§6)


def _clamp(v: float, lo: int, hi: int) -> int:
    if type(v) is not int:
        v = round(v)
    return lo if v < lo else (hi if v > hi else v)


def clamp_pwm(pwm: float) -> int:
    """Clamp a wheel PWM to -255..255 (Drive PWM, §3)."""
    return _clamp(pwm, -MAX_PWM, MAX_PWM)


def clamp_velocity(v_mmps: float) -> int:
    """Clamp a velocity to -500..500 mm/s (Drive, Drive Direct, §3)."""
    return _clamp(v_mmps, -MAX_VELOCITY_MMPS, MAX_VELOCITY_MMPS)


def clamp_radius(radius_mm: int) -> int:
    """Clamp a Drive radius to -2000..2000 mm, keeping the special radii (§3).

    32767 and -32768 mean straight, -1 / +1 turn in place clockwise / counter-clockwise.
    """
    if radius_mm in (RADIUS_STRAIGHT, -32768, RADIUS_TURN_CW, RADIUS_TURN_CCW):
        return radius_mm
    if radius_mm == 0:
        return RADIUS_STRAIGHT  # radius 0 is not defined by the spec; treat as straight
    return _clamp(radius_mm, -MAX_RADIUS_MM, MAX_RADIUS_MM)


_DRIVE_PWM_OP = int(Opcode.DRIVE_PWM)
_OP_I16_I16 = struct.Struct(">Bhh")  # the drive commands: opcode, two int16 big-endian (one pack per 20 ms command)


def encode_drive(velocity_mmps: int, radius_mm: int) -> bytes:
    """Drive (137): ``[137][vel hi][vel lo][rad hi][rad lo]``, values clamped (§3).

    Spec example: -200 mm/s at radius 500 mm -> ``[137][255][56][1][244]``.
    """
    return _OP_I16_I16.pack(Opcode.DRIVE, clamp_velocity(velocity_mmps), clamp_radius(radius_mm))


def encode_drive_direct(right_mmps: int, left_mmps: int) -> bytes:
    """Drive Direct (145): RIGHT wheel first, then left, int16 BE, -500..500 mm/s (§3)."""
    return _OP_I16_I16.pack(Opcode.DRIVE_DIRECT, clamp_velocity(right_mmps), clamp_velocity(left_mmps))


def encode_drive_pwm(right_pwm: int, left_pwm: int) -> bytes:
    """Drive PWM (146): RIGHT wheel first, then left, int16 BE, -255..255 (§3, §6)."""
    return _OP_I16_I16.pack(Opcode.DRIVE_PWM, clamp_pwm(right_pwm), clamp_pwm(left_pwm))


def encode_drive_pwm_clamped(right_pwm: int, left_pwm: int) -> bytes:
    """:func:`encode_drive_pwm` of PWMs already clamped (ints in -255..255: the clamp would keep them)."""
    return _OP_I16_I16.pack(_DRIVE_PWM_OP, right_pwm, left_pwm)


def encode_motors(
    side_brush: bool = False,
    vacuum: bool = False,
    main_brush: bool = False,
    side_brush_clockwise: bool = False,
    main_brush_outward: bool = False,
) -> bytes:
    """Motors (138): bit0 side brush, bit1 vacuum, bit2 main brush, bit3 side CW, bit4 main out."""
    bits = (
        int(side_brush)
        | int(vacuum) << 1
        | int(main_brush) << 2
        | int(side_brush_clockwise) << 3
        | int(main_brush_outward) << 4
    )
    return bytes([Opcode.MOTORS, bits])


def encode_pwm_motors(main_brush: int, side_brush: int, vacuum: int) -> bytes:
    """PWM Motors (144): main and side brush -127..127 (signed byte), vacuum 0..127."""
    return bytes([Opcode.PWM_MOTORS]) + struct.pack(
        ">bbB", _clamp(main_brush, -127, 127), _clamp(side_brush, -127, 127), _clamp(vacuum, 0, 127)
    )


def encode_leds(
    debris: bool = False,
    spot: bool = False,
    dock: bool = False,
    check_robot: bool = False,
    power_color: int = 0,
    power_intensity: int = 0,
) -> bytes:
    """LEDs (139): bits 0 Debris, 1 Spot, 2 Dock, 3 Check Robot; power colour 0 green..255 red.

    Spec example: ``[139][4][0][128]`` (Dock LED on, power LED green at half intensity).
    """
    bits = int(debris) | int(spot) << 1 | int(dock) << 2 | int(check_robot) << 3
    return bytes([Opcode.LEDS, bits, _clamp(power_color, 0, 255), _clamp(power_intensity, 0, 255)])


def encode_scheduling_leds(weekday_bits: int, scheduling_bits: int) -> bytes:
    """Scheduling LEDs (162): weekday bits (bit0 Sunday), scheduling bits."""
    return bytes([Opcode.SCHEDULING_LEDS, weekday_bits & 0x7F, scheduling_bits & 0x1F])


def encode_digit_leds_raw(d3: int, d2: int, d1: int, d0: int) -> bytes:
    """Digit LEDs Raw (163); the spec says it does not work in current Create 2 firmware."""
    return bytes([Opcode.DIGIT_LEDS_RAW, d3 & 0x7F, d2 & 0x7F, d1 & 0x7F, d0 & 0x7F])


def encode_digit_leds_ascii(text: str) -> bytes:
    """Digit LEDs ASCII (164): four characters, ASCII 32-126, digit 3 (left) first."""
    chars = (text + "    ")[:4]
    codes = [ord(c) if 32 <= ord(c) <= 126 else 32 for c in chars]
    return bytes([Opcode.DIGIT_LEDS_ASCII, *codes])


def encode_buttons(bits: int) -> bytes:
    """Buttons (165): push the buttons whose bits are set for 1/6 s (bit layout of packet 18)."""
    return bytes([Opcode.BUTTONS, bits & 0xFF])


def encode_song(song: int, notes: Sequence[tuple[int, int]]) -> bytes:
    """Song (140): ``[140][song 0-4][N 1-16][note][duration 1/64 s] x N`` (§3).

    Notes outside 31-127 are rests. Raises ``ValueError`` for a bad song number or note count.
    """
    if not 0 <= song <= 4:
        raise ValueError(f"song number must be 0..4, got {song}")
    if not 1 <= len(notes) <= 16:
        raise ValueError(f"a song has 1..16 notes, got {len(notes)}")
    out = bytearray([Opcode.SONG, song, len(notes)])
    for note, duration_64ths in notes:
        out += bytes([note & 0xFF, _clamp(duration_64ths, 0, 255)])
    return bytes(out)


def encode_play(song: int) -> bytes:
    """Play (141): play song 0-4."""
    if not 0 <= song <= 4:
        raise ValueError(f"song number must be 0..4, got {song}")
    return bytes([Opcode.PLAY, song])


def encode_sensors(packet_id: int) -> bytes:
    """Sensors (142): ``[142][id]``; the reply is the raw data bytes only."""
    packet_size(packet_id)  # raises for an unknown id
    return bytes([Opcode.SENSORS, packet_id])


def encode_query_list(ids: Sequence[int]) -> bytes:
    """Query List (149): ``[149][N][id1..idN]``."""
    for i in ids:
        packet_size(i)
    return bytes([Opcode.QUERY_LIST, len(ids), *ids])


def encode_stream(ids: Sequence[int]) -> bytes:
    """Stream (148): ``[148][N][ids]``; one frame every 15 ms (§5)."""
    for i in ids:
        packet_size(i)
    return bytes([Opcode.STREAM, len(ids), *ids])


def encode_pause_resume(resume: bool) -> bytes:
    """Pause/Resume Stream (150): 0 = pause, 1 = resume with the last list."""
    return bytes([Opcode.PAUSE_RESUME_STREAM, 1 if resume else 0])


def encode_baud(baud: int) -> bytes:
    """Baud (129): ``[129][code]``; wait 100 ms before sending at the new rate (§1)."""
    for code, rate in BAUD_CODES.items():
        if rate == baud:
            return bytes([Opcode.BAUD, code])
    raise ValueError(f"unsupported baud {baud}; supported: {sorted(BAUD_CODES.values())}")


def encode_schedule(days_bits: int, times: Sequence[tuple[int, int]]) -> bytes:
    """Schedule (167): days bitmask (bit0 Sunday) + 7 x (hour, minute), Sunday first."""
    if len(times) != 7:
        raise ValueError("a schedule has 7 (hour, minute) pairs, Sunday first")
    out = bytearray([Opcode.SCHEDULE, days_bits & 0x7F])
    for hour, minute in times:
        out += bytes([_clamp(hour, 0, 23), _clamp(minute, 0, 59)])
    return bytes(out)


def encode_set_day_time(day: int, hour: int, minute: int) -> bytes:
    """Set Day/Time (168): day 0-6 (Sunday = 0), hour 0-23, minute 0-59."""
    return bytes([Opcode.SET_DAY_TIME, _clamp(day, 0, 6), _clamp(hour, 0, 23), _clamp(minute, 0, 59)])


# ---------------------------------------------------------------------------------------------
# Sensor packets (§4, Spec p.23-32 and the table on p.39)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PacketSpec:
    """One sensor packet: id, record field name, size in bytes, signedness and units (§4)."""

    id: int
    field: str
    size: int
    signed: bool
    units: str = ""

    @property
    def struct_code(self) -> str:
        return {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h"}[(self.size, self.signed)]


_P = PacketSpec
PACKETS: dict[int, PacketSpec] = {
    p.id: p
    for p in (
        _P(7, "bumps_wheel_drops", 1, False, "bits: 0 bump R, 1 bump L, 2 drop R, 3 drop L"),
        _P(8, "wall", 1, False, "0-1"),
        _P(9, "cliff_left", 1, False, "0-1"),
        _P(10, "cliff_front_left", 1, False, "0-1"),
        _P(11, "cliff_front_right", 1, False, "0-1"),
        _P(12, "cliff_right", 1, False, "0-1"),
        _P(13, "virtual_wall", 1, False, "0-1"),
        _P(14, "wheel_overcurrents", 1, False, "bits: 0 side brush, 2 main brush, 3 R wheel, 4 L wheel"),
        _P(15, "dirt_detect", 1, False, "0-255"),
        _P(16, "unused_16", 1, False, "always 0"),
        _P(17, "ir_omni", 1, False, "IR character 0-255"),
        _P(18, "buttons", 1, False, "bits: 0 Clean .. 7 Clock"),
        _P(19, "distance_mm", 2, True, "mm since last request"),
        _P(20, "angle_deg", 2, True, "degrees since last request, CCW positive"),
        _P(21, "charging_state", 1, False, "0-5"),
        _P(22, "voltage_mv", 2, False, "mV"),
        _P(23, "current_ma", 2, True, "mA, negative when discharging"),
        _P(24, "temperature_c", 1, True, "deg C"),
        _P(25, "battery_charge_mah", 2, False, "mAh"),
        _P(26, "battery_capacity_mah", 2, False, "mAh"),
        _P(27, "wall_signal", 2, False, "0-1023"),
        _P(28, "cliff_left_signal", 2, False, "0-4095"),
        _P(29, "cliff_front_left_signal", 2, False, "0-4095"),
        _P(30, "cliff_front_right_signal", 2, False, "0-4095"),
        _P(31, "cliff_right_signal", 2, False, "0-4095"),
        _P(32, "unused_32", 1, False, ""),
        _P(33, "unused_33", 2, False, ""),
        _P(34, "charging_sources", 1, False, "bits: 0 internal charger, 1 home base"),
        _P(35, "oi_mode", 1, False, "0 Off, 1 Passive, 2 Safe, 3 Full"),
        _P(36, "song_number", 1, False, "0-15"),
        _P(37, "song_playing", 1, False, "0-1"),
        _P(38, "stream_packets", 1, False, "0-108"),
        _P(39, "requested_velocity_mmps", 2, True, "mm/s"),
        _P(40, "requested_radius_mm", 2, True, "mm"),
        _P(41, "requested_right_velocity_mmps", 2, True, "mm/s"),
        _P(42, "requested_left_velocity_mmps", 2, True, "mm/s"),
        _P(43, "left_encoder_counts", 2, True, "counts, wraps (int16)"),
        _P(44, "right_encoder_counts", 2, True, "counts, wraps (int16)"),
        _P(45, "light_bumper", 1, False, "bits: 0 L, 1 FL, 2 CL, 3 CR, 4 FR, 5 R"),
        _P(46, "light_bump_left_signal", 2, False, "0-4095"),
        _P(47, "light_bump_front_left_signal", 2, False, "0-4095"),
        _P(48, "light_bump_center_left_signal", 2, False, "0-4095"),
        _P(49, "light_bump_center_right_signal", 2, False, "0-4095"),
        _P(50, "light_bump_front_right_signal", 2, False, "0-4095"),
        _P(51, "light_bump_right_signal", 2, False, "0-4095"),
        _P(52, "ir_left", 1, False, "IR character 0-255"),
        _P(53, "ir_right", 1, False, "IR character 0-255"),
        _P(54, "left_motor_current_ma", 2, True, "mA"),
        _P(55, "right_motor_current_ma", 2, True, "mA"),
        _P(56, "main_brush_current_ma", 2, True, "mA"),
        _P(57, "side_brush_current_ma", 2, True, "mA"),
        _P(58, "stasis", 1, False, "bits: 0 toggling, 1 disabled"),
    )
}
"""Every Create 2 sensor packet, 7..58 (§4)."""
del _P

GROUPS: dict[int, tuple[int, ...]] = {
    0: tuple(range(7, 27)),
    1: tuple(range(7, 17)),
    2: tuple(range(17, 21)),
    3: tuple(range(21, 27)),
    4: tuple(range(27, 35)),
    5: tuple(range(35, 43)),
    6: tuple(range(7, 43)),
    100: tuple(range(7, 59)),
    101: tuple(range(43, 59)),
    106: tuple(range(46, 52)),
    107: tuple(range(54, 59)),
}
"""Group packets: the plain concatenation of their members' data (§4)."""

SENSOR_FIELDS: tuple[str, ...] = tuple(PACKETS[i].field for i in range(7, 59))
_ALL_IDS = tuple(range(7, 59))
FRAME_HEADER = 19


def packet_size(packet_id: int) -> int:
    """Data bytes of a packet or group id (raises ``KeyError`` for an unknown id)."""
    if packet_id in PACKETS:
        return PACKETS[packet_id].size
    if packet_id in GROUPS:
        return sum(PACKETS[i].size for i in GROUPS[packet_id])
    raise KeyError(f"unknown Create 2 sensor packet id {packet_id}")


def expand_ids(ids: Iterable[int]) -> list[int]:
    """Requested ids with groups replaced by their member packets, in order."""
    out: list[int] = []
    for i in ids:
        if i in GROUPS:
            out.extend(GROUPS[i])
        elif i in PACKETS:
            out.append(i)
        else:
            raise KeyError(f"unknown Create 2 sensor packet id {i}")
    return out


def frame_length(ids: Sequence[int]) -> int:
    """Bytes of one stream frame for ``ids``: header + N byte + Σ(1 + size) + checksum (§5)."""
    return 3 + sum(1 + packet_size(i) for i in ids)


def stream_fits(ids: Sequence[int], baud: int, period_ms: float = 15.0) -> bool:
    """Whether a stream frame of ``ids`` fits in one 15 ms period at ``baud`` (8N1 = 10 bits/byte)."""
    return frame_length(ids) * 10.0 <= baud * period_ms / 1000.0


def wrap_int16(v: int) -> int:
    """Wrap any integer to int16, as the OI reports the cumulative encoder counts (§4)."""
    return ((v + 32768) & 0xFFFF) - 32768


class Create2Sensors(NamedTuple):
    """One decoded set of sensor packets, raw OI values in the units of ``PACKETS`` (§4).

    A field is ``None`` when its packet was not requested. Field ``k`` is packet ``7 + k``.
    Bit fields are kept raw; the properties below spell out the Create 2 bits (packet 7:
    bit0 bump right, bit1 bump left, bit2 wheel drop right, bit3 wheel drop left).
    """

    bumps_wheel_drops: int | None = None
    wall: int | None = None
    cliff_left: int | None = None
    cliff_front_left: int | None = None
    cliff_front_right: int | None = None
    cliff_right: int | None = None
    virtual_wall: int | None = None
    wheel_overcurrents: int | None = None
    dirt_detect: int | None = None
    unused_16: int | None = None
    ir_omni: int | None = None
    buttons: int | None = None
    distance_mm: int | None = None
    angle_deg: int | None = None
    charging_state: int | None = None
    voltage_mv: int | None = None
    current_ma: int | None = None
    temperature_c: int | None = None
    battery_charge_mah: int | None = None
    battery_capacity_mah: int | None = None
    wall_signal: int | None = None
    cliff_left_signal: int | None = None
    cliff_front_left_signal: int | None = None
    cliff_front_right_signal: int | None = None
    cliff_right_signal: int | None = None
    unused_32: int | None = None
    unused_33: int | None = None
    charging_sources: int | None = None
    oi_mode: int | None = None
    song_number: int | None = None
    song_playing: int | None = None
    stream_packets: int | None = None
    requested_velocity_mmps: int | None = None
    requested_radius_mm: int | None = None
    requested_right_velocity_mmps: int | None = None
    requested_left_velocity_mmps: int | None = None
    left_encoder_counts: int | None = None
    right_encoder_counts: int | None = None
    light_bumper: int | None = None
    light_bump_left_signal: int | None = None
    light_bump_front_left_signal: int | None = None
    light_bump_center_left_signal: int | None = None
    light_bump_center_right_signal: int | None = None
    light_bump_front_right_signal: int | None = None
    light_bump_right_signal: int | None = None
    ir_left: int | None = None
    ir_right: int | None = None
    left_motor_current_ma: int | None = None
    right_motor_current_ma: int | None = None
    main_brush_current_ma: int | None = None
    side_brush_current_ma: int | None = None
    stasis: int | None = None

    def packet(self, packet_id: int) -> int | None:
        """The value of packet ``packet_id`` (7..58)."""
        return self[packet_id - 7]

    @property
    def bump_right(self) -> bool:
        return bool((self.bumps_wheel_drops or 0) & 0x01)

    @property
    def bump_left(self) -> bool:
        return bool((self.bumps_wheel_drops or 0) & 0x02)

    @property
    def wheel_drop_right(self) -> bool:
        return bool((self.bumps_wheel_drops or 0) & 0x04)

    @property
    def wheel_drop_left(self) -> bool:
        return bool((self.bumps_wheel_drops or 0) & 0x08)

    @property
    def cliffs(self) -> tuple[bool, bool, bool, bool]:
        """(left, front-left, front-right, right), False where not requested."""
        return (
            bool(self.cliff_left),
            bool(self.cliff_front_left),
            bool(self.cliff_front_right),
            bool(self.cliff_right),
        )


assert len(Create2Sensors._fields) == 52 and Create2Sensors._fields == SENSOR_FIELDS


@functools.lru_cache(maxsize=64)
def _data_struct_cached(ids: tuple[int, ...], with_ids: bool) -> tuple[struct.Struct, tuple[int, ...]]:
    st, order = _build_data_struct(ids, with_ids)
    return st, tuple(order)


def _data_struct(ids: Sequence[int], with_ids: bool) -> tuple[struct.Struct, list[int]]:
    """A Struct for the data of ``ids`` (id bytes skipped with ``x`` when ``with_ids``) and the
    packet id of every value it unpacks, in order (cached per list)."""
    st, order = _data_struct_cached(tuple(ids), with_ids)
    return st, list(order)


def _build_data_struct(ids: Sequence[int], with_ids: bool) -> tuple[struct.Struct, list[int]]:
    fmt = [">"]
    order: list[int] = []
    for i in ids:
        if with_ids:
            fmt.append("x")
        for member in expand_ids([i]):
            fmt.append(PACKETS[member].struct_code)
            order.append(member)
    return struct.Struct("".join(fmt)), order


def decode_data(ids: Sequence[int], data: bytes) -> Create2Sensors:
    """Decode the raw reply of Sensors (142) or Query List (149) for ``ids`` (no id bytes).

    Raises ``ValueError`` if ``data`` is not exactly as long as the ids need.
    """
    st, order = _data_struct_cached(tuple(ids), False)
    if len(data) != st.size:
        raise ValueError(f"expected {st.size} data bytes for packets {list(ids)}, got {len(data)}")
    if order == _ALL_IDS:  # group 100: the values are already in record order
        return tuple.__new__(Create2Sensors, st.unpack(data))
    values: list[int | None] = [None] * 52
    for pid, v in zip(order, st.unpack(data), strict=True):
        values[pid - 7] = v
    return Create2Sensors(*values)


def encode_values(ids: Sequence[int], values: Create2Sensors) -> bytes:
    """The raw data bytes of ``ids`` for a record (what Sensors/Query List return).

    ``None`` is sent as 0; a value outside its packet's range is saturated to it.
    """
    st, order = _data_struct(ids, with_ids=False)
    args = [values[pid - 7] or 0 for pid in order]
    try:
        return st.pack(*args)
    except struct.error:
        ranges = [_range(PACKETS[pid]) for pid in order]
        return st.pack(*[max(lo, min(hi, int(v))) for v, (lo, hi) in zip(args, ranges)])


def checksum(body: bytes | bytearray) -> int:
    """Checksum byte that makes the low byte of the sum of all frame bytes zero (§5)."""
    return (-sum(body)) & 0xFF


def encode_frame(ids: Sequence[int], values: Create2Sensors) -> bytes:
    """A stream frame ``[19][N][id1][data1..]..[checksum]`` for ``values`` (§5)."""
    body = bytearray([FRAME_HEADER, 0])
    for i in ids:
        body.append(i)
        body += encode_values([i], values)
    body[1] = len(body) - 2
    body.append(checksum(body))
    return bytes(body)


_BYTE: tuple[bytes, ...] = tuple(bytes((b,)) for b in range(256))

_TEXT_RUN = re.compile(rb"[\x20-\x7e]{6,}")
_PRINTABLE = bytes(range(0x20, 0x7F))
_TEXT_LINE_MAX = 256  # characters kept of one stray text line (a banner line is ~50)


def _text_tail_start(data: bytes) -> int:
    """Where the printable-ASCII run that ends ``data`` begins (``len(data)`` if it ends otherwise).

    One backward scan (``bytes.rstrip``), linear in the run's length. (An anchored regex
    ``[ -~]*\\Z`` searched forwards retries from every start of a run that does not reach the end:
    quadratic, 1 s for 16 KB of text followed by a line break.)
    """
    return len(data.rstrip(_PRINTABLE))


class FrameEncoder:
    """Builds stream frames for one fixed list of ids quickly (the emulator's side of §5).

    ``encode(values)`` packs ``[19][N][id1][data1..]..`` with one precompiled ``struct.Struct``
    and appends the checksum. Values outside a packet's range are saturated to it.
    """

    def __init__(self, ids: Sequence[int]) -> None:
        self.ids = tuple(ids)
        fmt = [">BB"]
        self._layout: list[int | None] = []  # None = a constant (header, N, id byte)
        consts: list[int] = []
        for i in self.ids:
            fmt.append("B")
            self._layout.append(None)
            consts.append(i)
            for member in expand_ids([i]):
                fmt.append(PACKETS[member].struct_code)
                self._layout.append(member - 7)
        self._struct = struct.Struct("".join(fmt))
        self.n_byte = self._struct.size - 2
        if self.n_byte > 255:
            raise ValueError(f"stream list too long: N = {self.n_byte} > 255")
        self._consts = consts
        self._slots = [k for k in self._layout if k is not None]
        self._template: list[int] = [FRAME_HEADER, self.n_byte]
        self._positions: list[tuple[int, int]] = []  # (position in args, record slot)
        ci = 0
        for pos, k in enumerate(self._layout):
            if k is None:
                self._template.append(consts[ci])
                ci += 1
            else:
                self._template.append(0)
                self._positions.append((pos + 2, k))
        self._ranges = [_range(PACKETS[k + 7]) for _, k in self._positions]
        # group 100 (or one list of 7..58 in order): the record's values follow [19][N][id] as they are
        self._whole = (
            len(self.ids) == 1
            and self._positions == [(3 + k, k) for k in range(52)]
            and self._template[2] == self.ids[0]
        )
        # the low 16 bits of Adler-32 are 1 + the byte sum while 255 * L < 65521 (see StreamDecoder)
        self._fast_sum = 255 * self._struct.size < 65521

    @property
    def frame_len(self) -> int:
        return self._struct.size + 1

    def encode(self, values: Sequence[int | None]) -> bytes:
        """The frame for ``values`` (a :class:`Create2Sensors` or any 52-long sequence).

        For group 100 the values are packed as they are when they all pack (ints in range: the
        emulator's case); the general path below (``None`` as 0, saturation) gives the same bytes
        then, and is taken for anything else."""
        if self._whole and len(values) == 52:
            try:
                body = self._struct.pack(FRAME_HEADER, self.n_byte, self.ids[0], *values)
            except struct.error:
                pass
            else:
                total = (zlib.adler32(body) & 0xFFFF) - 1 if self._fast_sum else sum(body)
                return body + _BYTE[-total & 0xFF]
        args = self._template[:]
        for pos, k in self._positions:
            args[pos] = values[k] or 0
        try:
            body = self._struct.pack(*args)
        except struct.error:
            for (pos, _), (lo, hi) in zip(self._positions, self._ranges):
                args[pos] = max(lo, min(hi, int(args[pos])))
            body = self._struct.pack(*args)
        return body + bytes([(-sum(body)) & 0xFF])


def _range(p: PacketSpec) -> tuple[int, int]:
    bits = 8 * p.size
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if p.signed else (0, (1 << bits) - 1)


class StreamDecoder:
    """Frames and decodes a Create 2 sensor stream from arbitrary byte chunks (§5).

    A frame is ``[19][N][id1][data1...]...[checksum]``. ``feed()`` looks for the 19 header, checks
    that N equals the length of the requested list, that every id byte is the requested id, and
    that the low byte of the sum of the frame is 0; only then is the frame decoded. On any
    mismatch it skips one byte and looks again, so stray ASCII (the reset banner
    ``r3-robot/tags/release-stm32-3.7.7``), truncated frames and flipped bits cost only the frames
    they touch. A frame that passes is still given up in favour of a later header inside it that
    also passes (a truncated frame followed by an intact one must not swallow the intact one).

    Counters (only grow): ``frames_ok``, ``frames_dropped`` (candidate frames that began with
    the right ``[19][N][first id]`` but failed a later id or the checksum, or were superseded),
    ``bytes_skipped``
    (bytes that were not part of a decoded frame), ``frames_overlapped`` (frames whose header
    byte was the previous frame's checksum byte). Every byte fed is accounted for:
    ``bytes_skipped + buffered + frames_ok * frame_len - frames_overlapped`` = bytes fed.
    """

    def __init__(self, ids: Sequence[int], max_buffer_bytes: int = 4096) -> None:
        if not ids:
            raise ValueError("a stream needs at least one packet id")
        self.ids = tuple(ids)
        for i in self.ids:
            packet_size(i)
        self.frame_len = frame_length(self.ids)
        self.n_byte = self.frame_len - 3
        if self.n_byte > 255:
            raise ValueError(f"stream list too long: N = {self.n_byte} > 255")
        self._struct, order = _data_struct(self.ids, with_ids=True)
        self._identity = order == list(range(7, 59))  # group 100 (or 7..58 in order): no reordering
        self._slots = [pid - 7 for pid in order]
        # id byte offsets inside the frame (for the id check)
        self._id_checks: list[tuple[int, int]] = []
        off = 2
        for i in self.ids:
            self._id_checks.append((off, i))
            off += 1 + packet_size(i)
        self._prefix = bytes([FRAME_HEADER, self.n_byte, self.ids[0]])
        # The low 16 bits of Adler-32 are 1 + Σ bytes mod 65521 (RFC 1950 §9), i.e. exactly
        # 1 + Σ while 255·L < 65521: the frame sum in C instead of a Python-level sum().
        self._fast_sum = 255 * self.frame_len < 65521
        self._buf = bytearray()
        self.max_buffer_bytes = max(max_buffer_bytes, 2 * self.frame_len)
        self.frames_ok = 0
        self.frames_dropped = 0
        self.bytes_skipped = 0
        self.frames_overlapped = 0
        self.text_lines: deque[str] = deque(maxlen=16)
        self._text_carry = b""

    @property
    def firmware(self) -> str | None:
        """The firmware line of a Reset banner seen among skipped bytes (``r3-robot/...``), if any."""
        for line in reversed(self.text_lines):
            if "r3-robot" in line or "release" in line:
                return line
        return None

    def _collect_text(self, skipped: bytes | bytearray) -> None:
        """Keep printable runs of skipped bytes (stray firmware text) as lines, for diagnostics."""
        data = self._text_carry + bytes(skipped)
        cut = _text_tail_start(data)
        self._text_carry = data[cut:][-_TEXT_LINE_MAX:]  # a printable run that may go on in the next chunk
        for m in _TEXT_RUN.finditer(data, 0, cut):
            self.text_lines.append(data[m.start() : min(m.end(), m.start() + _TEXT_LINE_MAX)].decode("ascii"))

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); counters are kept."""
        self.bytes_skipped += len(self._buf)
        self._buf.clear()

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def stats(self) -> dict[str, int]:
        return {
            "frames_ok": self.frames_ok,
            "frames_dropped": self.frames_dropped,
            "bytes_skipped": self.bytes_skipped,
            "frames_overlapped": self.frames_overlapped,
        }

    def _valid_at(self, buf: bytearray, p: int) -> bool:
        """Whether a complete frame starting at ``p`` passes the N, id and checksum checks."""
        if buf[p + 1] != self.n_byte:
            return False
        for off, pid in self._id_checks:
            if buf[p + off] != pid:
                return False
        return self._sum_ok(buf[p : p + self.frame_len])

    def _sum_ok(self, window: bytearray) -> bool:
        """§5: the low byte of the sum of every frame byte, checksum included, is 0."""
        if self._fast_sum:
            return (zlib.adler32(window) & 0xFFFF) - 1 & 0xFF == 0
        return sum(window) & 0xFF == 0

    def _decode_at(self, buf: bytearray, p: int) -> Create2Sensors:
        values = self._struct.unpack_from(buf, p + 2)
        if self._identity:
            return tuple.__new__(Create2Sensors, values)
        return self._place(values)

    def _place(self, values: tuple[int, ...]) -> Create2Sensors:
        """Values of a partial list into their record slots (None elsewhere)."""
        slots: list[int | None] = [None] * 52
        for k, v in zip(self._slots, values):
            slots[k] = v
        return tuple.__new__(Create2Sensors, slots)

    def feed(self, chunk: bytes | bytearray) -> list[Create2Sensors]:
        """Add bytes and return every complete, valid frame decoded so far, oldest first.

        A frame whose last two bytes could begin the next header is held back until the next
        bytes show whether it was a truncated frame (about 1 frame in 256, for one period).
        """
        self._buf += chunk
        return self._drain(final=False)

    def flush(self) -> list[Create2Sensors]:
        """At the end of the input: release valid frames held back for look-ahead."""
        return self._drain(final=True)

    def _drain(self, final: bool) -> list[Create2Sensors]:
        buf = self._buf
        out: list[Create2Sensors] = []
        L = self.frame_len
        N = self.n_byte
        n = len(buf)
        p = 0
        ok = 0
        prefix = self._prefix  # [19][N][first id]
        more_ids = self._id_checks[1:]
        adler = zlib.adler32  # see _sum_ok
        fast_sum = self._fast_sum
        unpack_from = self._struct.unpack_from
        identity = self._identity
        new = tuple.__new__
        while p < n:
            if not buf.startswith(prefix, p):
                # §5: resync on the 19 header, then N must fit the requested list
                h = buf.find(FRAME_HEADER, p)
                if h < 0:
                    self.bytes_skipped += n - p
                    self._collect_text(buf[p:n])
                    p = n
                    break
                if h > p:
                    self.bytes_skipped += h - p
                    self._collect_text(buf[p:h])
                    p = h
                if n - p < 3 and prefix.startswith(buf[p:n]):
                    break  # the start of a header: wait for the rest
                if not buf.startswith(prefix, p):
                    self.bytes_skipped += 1
                    p += 1
                    continue
            if n - p < L:
                break  # wait for the whole frame
            # every id byte must be the requested id, and the low byte of the frame's sum 0
            valid = True
            for off, pid in more_ids:
                if buf[p + off] != pid:
                    valid = False
                    break
            window = buf[p : p + L]
            if not valid or ((adler(window) & 0xFFFF) - 1 if fast_sum else sum(window)) & 0xFF:
                self.frames_dropped += 1
                self.bytes_skipped += 1
                p += 1
                continue
            # A later header inside this frame that is itself a valid frame wins (the frame at
            # p is then a truncated frame whose tail happens to pass the checksum). A header in
            # the checksum byte (q = p + L - 1) is kept *with* the frame at p: both are valid and
            # share one byte (an intact frame whose checksum is 19, then a frame that lost its
            # header byte). Such a header needs up to two bytes past the frame to be seen.
            end = p + L + 2
            if end > n:
                end = n
            q = buf.find(prefix, p + 1, end)
            superseded = overlap = waiting = False
            while q >= 0:
                if n - q < L:
                    waiting = not final
                    break
                if self._valid_at(buf, q):
                    if q == p + L - 1:
                        overlap = True
                    else:
                        superseded = True
                    break
                q = buf.find(prefix, q + 1, end)
            if not (superseded or overlap or waiting or final):
                past = n - p - L  # bytes seen past this frame
                if past == 0:  # a header cut off by the chunk end: [19] or [19][N] at the end
                    waiting = buf[n - 1] == FRAME_HEADER or (buf[n - 2] == FRAME_HEADER and buf[n - 1] == N)
                elif past == 1:
                    waiting = buf[n - 2] == FRAME_HEADER and buf[n - 1] == N
            if waiting:
                break
            if superseded:
                self.frames_dropped += 1
                self.bytes_skipped += q - p
                p = q
                continue
            values = unpack_from(buf, p + 2)
            out.append(new(Create2Sensors, values) if identity else self._place(values))
            ok += 1
            p += L
            if overlap:
                out.append(self._decode_at(buf, q))
                ok += 1
                self.frames_overlapped += 1
                p = q + L
        self.frames_ok += ok
        del buf[:p]
        if len(buf) > self.max_buffer_bytes:  # never reached by a sane stream; bounds memory
            drop = len(buf) - self.frame_len
            self.bytes_skipped += drop
            del buf[:drop]
        return out
