"""A byte-exact iRobot Create 2 Open Interface emulator, and a small kinematic body for it.

``Create2Emulator(body)`` implements the Emulator protocol of ``devices/transport.py``
(``receive(data, t_s)`` / ``poll(t_s) -> bytes``): the OI state machine Off / Passive / Safe /
Full (``shared/protocols/create2.md`` §2), every opcode of §3 parsed with its exact data-byte
count (a command waits until all its data bytes have arrived), Sensors (142), Query List (149),
Stream (148) with one frame every 15 ms of the emulator's clock (§5), Pause/Resume (150), the
Reset banner and Baud. Sensor values come from ``body.physical()`` plus the OI-side packets
(35 mode, 36-38 songs and stream count, 39-42 requested velocities, 19/20 distance and angle
since the last request); encoders are reported as wrapped int16.

``StandaloneBody`` is a diff-drive body (wheel base 235 mm, first-order motor lag, PWM 255 ≈
500 mm/s) for tests and demos; the simulated world provides its own ``Create2Body``.

Fault hooks for tests: :meth:`Create2Emulator.inject`, :meth:`~Create2Emulator.flip_bit`,
:meth:`~Create2Emulator.drop_bytes`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pacavatar.devices.mobile_base import create2_codec as oi
from pacavatar.devices.mobile_base.body import Create2Body, Create2Physical
from pacavatar.msgs import BaseMode

__all__ = [
    "Create2Emulator",
    "DEFAULT_RESET_BANNER",
    "StandaloneBody",
    "StandaloneBodyConfig",
    "safe_mode_trip",
]

log = logging.getLogger(__name__)

STREAM_PERIOD_S = 0.015  # §1, §5: sensors refresh and stream frames every 15 ms
PASSIVE_SLEEP_S = 300.0  # §1: in Passive the robot sleeps after 5 min without commands
ROBOT_RADIUS_MM = 170.0  # Create 2 is ~340 mm across; used for the backward-turn cliff rule (§2)

DEFAULT_RESET_BANNER = (
    b"bl-start\r\n"
    b"STR730\r\n"
    b"bootloader id: #x47186549 82ECCFFF\r\n"
    b"bootloader info rev: #xF000\r\n"
    b"bootloader rev: #x0001\r\n"
    b"2007-05-14-1715-L\r\n"
    b"Roomba by iRobot!\r\n"
    b"str730\r\n"
    b"2012-03-22-1549-L\r\n"
    b"battery-current-zero 252\r\n"
    b"\r\n"
    b"r3-robot/tags/release-stm32-3.7.7:6216 CLEAN\r\n"
    b"\r\n"
)
"""Text the emulator prints on Reset (7). Only the firmware line ``r3-robot/tags/release-stm32-3.7.7``
is documented (§3, pycreate2 #12); the other lines are illustrative stray ASCII for resync tests."""

_ACTUATOR_OPCODES = frozenset(
    {
        oi.Opcode.DRIVE,
        oi.Opcode.DRIVE_DIRECT,
        oi.Opcode.DRIVE_PWM,
        oi.Opcode.MOTORS,
        oi.Opcode.PWM_MOTORS,
        oi.Opcode.LEDS,
        oi.Opcode.SCHEDULING_LEDS,
        oi.Opcode.DIGIT_LEDS_RAW,
        oi.Opcode.DIGIT_LEDS_ASCII,
        oi.Opcode.PLAY,
    }
)
"""Commands that only act in Safe and Full (§3 'modes' column); ignored in Passive and Off."""
_DRIVE_PWM = int(oi.Opcode.DRIVE_PWM)
_SAFE_OR_FULL = (BaseMode.SAFE, BaseMode.FULL)
_new_record = tuple.__new__
_HH = struct.Struct(">hh")  # two int16 big-endian: the data of Drive, Drive Direct and Drive PWM


def safe_mode_trip(phys: Create2Physical, right_cmd: float, left_cmd: float, radius_mm: int | None = None) -> str:
    """Why Safe mode would stop the motors and revert to Passive now, or ``""`` (§2).

    Triggers: a wheel drop on any wheel; a cliff while moving forward (mean commanded wheel
    value > 0), or moving backward with a turning radius under one robot radius; the charger
    plugged in and powered (any charging source).
    """
    if phys.wheel_drop_left or phys.wheel_drop_right:
        return "wheel drop"
    cliff = phys.cliff_left or phys.cliff_front_left or phys.cliff_front_right or phys.cliff_right
    mean = right_cmd + left_cmd
    if cliff:
        if mean > 0:
            return "cliff while moving forward"
        if mean < 0 and radius_mm is not None and abs(radius_mm) < ROBOT_RADIUS_MM:
            return "cliff while turning backward"
    if phys.charging_sources:
        return "charger plugged in"
    return ""


def _drive_to_wheels(velocity_mmps: int, radius_mm: int, wheel_base_mm: float) -> tuple[int, int]:
    """Drive (137) velocity and radius -> (right, left) wheel speeds in mm/s (§3)."""
    if radius_mm in (oi.RADIUS_STRAIGHT, -32768):
        return velocity_mmps, velocity_mmps
    if radius_mm == oi.RADIUS_TURN_CW:  # turn in place clockwise: right backward, left forward
        return -velocity_mmps, velocity_mmps
    if radius_mm == oi.RADIUS_TURN_CCW:
        return velocity_mmps, -velocity_mmps
    half = wheel_base_mm / 2.0
    right = velocity_mmps * (radius_mm + half) / radius_mm  # positive radius turns left
    left = velocity_mmps * (radius_mm - half) / radius_mm
    return oi.clamp_velocity(right), oi.clamp_velocity(left)


class Create2Emulator:
    """The Create 2 OI over bytes (see the module docstring).

    ``baud`` is the rate the robot talks at (115200 by default, 19200 after the BRC/button
    procedure of §1); it only decides whether a stream list fits in 15 ms: a frame that does not
    fit is sent only every k-th period (counted in ``frames_overrun``; the spec only says such a
    stream "breaks").

    Simplifications: cleaning commands (Spot, Clean, Max, Seek Dock, Power) only change the mode
    to Passive; Motors, PWM Motors, Buttons, Schedule and Set Day/Time are parsed but have no
    effect; after 5 min in Passive without commands the emulated robot sleeps (Off) and a Start
    wakes it, where a real one needs a BRC pulse or a button (§1, §8).
    """

    def __init__(
        self,
        body: Create2Body,
        baud: int = 115200,
        reset_banner: bytes = DEFAULT_RESET_BANNER,
        wheel_base_mm: float = oi.WHEEL_BASE_MM,
    ) -> None:
        if baud not in oi.BAUD_CODES.values():
            raise ValueError(f"unsupported baud {baud}")
        self.body = body
        self.baud = baud
        self.reset_banner = reset_banner
        self.wheel_base_mm = wheel_base_mm
        self.mode = BaseMode.OFF
        self._in = bytearray()
        self._out = bytearray()
        self._t_s = float("-inf")
        self._dirty = True
        self._last_cmd_t_s = 0.0
        # OI state
        self._right_cmd = 0.0  # last commanded wheel values (PWM or mm/s), for the Safe rules
        self._left_cmd = 0.0
        self._radius_mm: int | None = None
        self.requested_velocity_mmps = 0
        self.requested_radius_mm = 0
        self.requested_right_mmps = 0
        self.requested_left_mmps = 0
        self.songs: dict[int, list[tuple[int, int]]] = {}
        self.song_number = 0
        self._song_end_t_s = -1.0
        self.leds = (0, 0, 0)
        self.digits = b"    "
        self._stream_ids: tuple[int, ...] = ()
        self._stream_encoder: oi.FrameEncoder | None = None
        self._stream_on = False
        self._next_frame_t_s = 0.0
        self._stream_t0_s = 0.0
        self._frame_every = 1
        self._frame_index = 0
        self._wanted: dict[tuple[int, ...], frozenset[int]] = {}
        self._dist_ref: tuple[int, int] | None = None
        self._angle_ref: tuple[int, int] | None = None
        # fault hooks: (absolute output byte index, bit) flips and [start, start + n) drops
        self._tx_index = 0
        self._flips: list[tuple[int, int]] = []
        self._drops: list[tuple[int, int]] = []
        # counters
        self.frames_sent = 0
        self.frames_overrun = 0
        self.commands = 0
        self.commands_ignored = 0
        self.unknown_bytes = 0
        self.safety_trips = 0
        self.last_trip_reason = ""

    # -- Emulator protocol ----------------------------------------------------------------

    def receive(self, data: bytes, t_s: float) -> None:
        """Bytes from the host at ``t_s`` seconds: parse every complete command."""
        self._advance(t_s)
        self._in += data
        buf = self._in
        p = 0
        while p < len(buf):
            op = buf[p]
            if op not in oi.COMMAND_DATA_BYTES:
                self.unknown_bytes += 1
                p += 1
                continue
            n = oi.command_length(buf, p)
            if n is None or len(buf) - p < n:
                break  # §2: a command always waits for all of its data bytes
            self._execute(op, bytes(buf[p + 1 : p + n]), t_s)
            p += n
        del buf[:p]

    def poll(self, t_s: float) -> bytes:
        """Bytes the robot has sent by ``t_s`` seconds (stream frames, replies, banner text)."""
        self._advance(t_s)
        if not self._out:
            return b""
        out = bytes(self._out)
        self._out.clear()
        return self._apply_faults(out)

    # -- fault hooks (tests) --------------------------------------------------------------

    def inject(self, data: bytes) -> None:
        """Send raw bytes to the host before anything else still to come (stray text, garbage)."""
        self._out += data

    def flip_bit(self, after_bytes: int, bit: int = 0) -> None:
        """Flip ``bit`` of the output byte ``after_bytes`` bytes on (0 = the next byte poll() returns)."""
        self._flips.append((self._tx_index + after_bytes, bit & 7))

    def drop_bytes(self, after_bytes: int, n: int) -> None:
        """Drop ``n`` output bytes starting ``after_bytes`` bytes on (0 = the next byte poll() returns)."""
        start = self._tx_index + after_bytes
        self._drops.append((start, start + n))

    def _apply_faults(self, out: bytes) -> bytes:
        start = self._tx_index
        self._tx_index += len(out)
        if not self._flips and not self._drops:
            return out
        end = self._tx_index
        b = bytearray(out)
        keep_flips = []
        for idx, bit in self._flips:
            if start <= idx < end:
                b[idx - start] ^= 1 << bit
            elif idx >= end:
                keep_flips.append((idx, bit))
        self._flips = keep_flips
        keep_drops = []
        mask = [True] * len(b)
        for lo, hi in self._drops:
            for idx in range(max(lo, start), min(hi, end)):
                mask[idx - start] = False
            if hi > end:
                keep_drops.append((max(lo, end), hi))
        self._drops = keep_drops
        return bytes(x for x, keep in zip(b, mask) if keep)

    # -- time -----------------------------------------------------------------------------

    def _advance(self, t_s: float) -> None:
        if t_s < self._t_s:
            t_s = self._t_s  # never go back in time (a wall clock read out of order)
        elif t_s == self._t_s and not self._dirty:
            return  # nothing is due and no command changed anything since the last call
        self._t_s = t_s
        self._dirty = False
        ph: Create2Physical | None = None
        if self.mode == BaseMode.SAFE:
            ph = self.body.physical()
            self._check_safety(ph)
        if self.mode == BaseMode.PASSIVE and t_s - self._last_cmd_t_s > PASSIVE_SLEEP_S:
            log.info("Create 2 emulator: asleep after %.0f s in Passive without commands", PASSIVE_SLEEP_S)
            self.mode = BaseMode.OFF
            self._stream_on = False
        if self._stream_on and self._next_frame_t_s <= t_s:
            # Frames due since the last call; the body is sampled once, at t_s.
            if ph is None:
                ph = self.body.physical()
            assert self._stream_encoder is not None
            while self._next_frame_t_s <= t_s:
                if self._frame_index % self._frame_every == 0:
                    self._out += self._stream_encoder.encode(self._values(self._stream_ids, ph))
                    self.frames_sent += 1
                else:
                    self.frames_overrun += 1
                self._frame_index += 1
                self._next_frame_t_s = self._stream_t0_s + self._frame_index * STREAM_PERIOD_S

    def _check_safety(self, ph: Create2Physical | None = None) -> None:
        if ph is None:
            ph = self.body.physical()
        reason = safe_mode_trip(ph, self._right_cmd, self._left_cmd, self._radius_mm)
        if reason:
            log.info("Create 2 emulator: Safe -> Passive (%s)", reason)
            self.safety_trips += 1
            self.last_trip_reason = reason
            self._stop_motors()
            self.mode = BaseMode.PASSIVE

    def _stop_motors(self) -> None:
        self.body.drive_pwm(0, 0)
        self._right_cmd = self._left_cmd = 0.0
        self._radius_mm = None

    # -- commands -------------------------------------------------------------------------

    def _execute(self, op: int, data: bytes, t_s: float) -> None:
        self.commands += 1
        self._dirty = True
        self._last_cmd_t_s = t_s
        if op == _DRIVE_PWM and self.mode in _SAFE_OR_FULL:  # the 50 Hz command: straight to its branch below
            right, left = _HH.unpack(data)  # int16s: clamp_pwm's clamp, inline
            right = -oi.MAX_PWM if right < -oi.MAX_PWM else (oi.MAX_PWM if right > oi.MAX_PWM else right)
            left = -oi.MAX_PWM if left < -oi.MAX_PWM else (oi.MAX_PWM if left > oi.MAX_PWM else left)
            self._right_cmd, self._left_cmd, self._radius_mm = right, left, None
            self.body.drive_pwm(right, left)
            return
        Op = oi.Opcode
        if op == Op.RESET:  # always: as if the battery were reinserted; goes to Off
            self._stop_motors()
            self.mode = BaseMode.OFF
            self._stream_on = False
            self._stream_ids = ()
            self.songs.clear()
            self._out += self.reset_banner
            return
        if op == Op.START:
            if self.mode == BaseMode.OFF:
                self._dist_ref = self._angle_ref = None
            self.mode = BaseMode.PASSIVE  # from any mode (§2)
            self._stop_motors()
            return
        if self.mode == BaseMode.OFF:  # §2: in Off the OI only listens for Start
            self.commands_ignored += 1
            return
        if op in _ACTUATOR_OPCODES and self.mode == BaseMode.PASSIVE:
            self.commands_ignored += 1  # §2: actuator commands are ignored in Passive
            return
        if op == Op.STOP:
            self._stop_motors()
            self.mode = BaseMode.OFF
            self._stream_on = False
        elif op == Op.BAUD:
            if data[0] in oi.BAUD_CODES:
                self.baud = oi.BAUD_CODES[data[0]]
                self._set_stream(self._stream_ids, self._stream_on, t_s)
        elif op in (Op.SAFE, Op.CONTROL):
            self.mode = BaseMode.SAFE
            self.leds = (0, 0, 0)  # entering Safe turns all LEDs off
            self._check_safety()
        elif op == Op.FULL:
            self.mode = BaseMode.FULL
        elif op in (Op.POWER, Op.SPOT, Op.CLEAN, Op.MAX, Op.SEEK_DOCK):
            self._stop_motors()  # cleaning is not emulated: the robot just goes Passive
            self.mode = BaseMode.PASSIVE
        elif op == Op.DRIVE:
            v, r = _unpack_hh(data)
            v, r = oi.clamp_velocity(v), oi.clamp_radius(r)  # radius 0 is taken as straight
            self.requested_velocity_mmps, self.requested_radius_mm = v, r
            right, left = _drive_to_wheels(v, r, self.wheel_base_mm)
            self._right_cmd, self._left_cmd, self._radius_mm = right, left, r
            self.body.drive_direct(right, left)
        elif op == Op.DRIVE_DIRECT:
            right, left = (oi.clamp_velocity(x) for x in _unpack_hh(data))
            self.requested_right_mmps, self.requested_left_mmps = right, left
            self._right_cmd, self._left_cmd, self._radius_mm = right, left, None
            self.body.drive_direct(right, left)
        elif op == Op.DRIVE_PWM:
            right, left = (oi.clamp_pwm(x) for x in _unpack_hh(data))
            self._right_cmd, self._left_cmd, self._radius_mm = right, left, None
            self.body.drive_pwm(right, left)
        elif op == Op.LEDS:
            self.leds = (data[0], data[1], data[2])
        elif op == Op.DIGIT_LEDS_ASCII:
            self.digits = data
        elif op == Op.SONG:
            song, n = data[0], data[1]
            if song <= 4 and 1 <= n <= 16:
                self.songs[song] = [(data[2 + 2 * k], data[3 + 2 * k]) for k in range(n)]
        elif op == Op.PLAY:
            song = data[0]
            if song in self.songs:
                self.song_number = song
                self._song_end_t_s = t_s + sum(d for _, d in self.songs[song]) / 64.0
        elif op == Op.SENSORS:
            self._reply([data[0]])
        elif op == Op.QUERY_LIST:
            self._reply(list(data[1:]))
        elif op == Op.STREAM:
            ids = tuple(i for i in data[1:] if i in oi.PACKETS or i in oi.GROUPS)
            self._stream_on = False  # a new Stream command restarts the schedule: a frame at once
            self._set_stream(ids, bool(ids), t_s)
        elif op == Op.PAUSE_RESUME_STREAM:
            self._set_stream(self._stream_ids, data[0] == 1 and bool(self._stream_ids), t_s)
        # Motors, PWM Motors, Scheduling LEDs, Digit LEDs Raw, Buttons, Schedule and Set Day/Time
        # are parsed (their data bytes consumed) but have no emulated effect.

    def _reply(self, ids: list[int]) -> None:
        ids = [i for i in ids if i in oi.PACKETS or i in oi.GROUPS]
        if ids:
            self._out += oi.encode_values(ids, self._values(ids))

    def _set_stream(self, ids: tuple[int, ...], on: bool, t_s: float) -> None:
        was_on = self._stream_on
        self._stream_ids = ids
        self._stream_on = on
        if not on:
            return
        try:
            self._stream_encoder = oi.FrameEncoder(ids)
        except ValueError:  # N would not fit its byte: no frame can describe this list
            log.warning("Create 2 emulator: stream list %s is too long for one frame; ignored", list(ids))
            self._stream_on = False
            self._stream_ids = ()
            return
        period_bytes = self.baud / 10.0 * STREAM_PERIOD_S
        self._frame_every = max(1, math.ceil(self._stream_encoder.frame_len / period_bytes))
        if self._frame_every > 1:
            log.warning(
                "Create 2 emulator: a %d-byte stream frame does not fit 15 ms at %d baud",
                self._stream_encoder.frame_len,
                self.baud,
            )
        if not was_on:
            self._stream_t0_s = self._next_frame_t_s = t_s  # first frame at once, then every 15 ms
            self._frame_index = 0

    # -- sensor values --------------------------------------------------------------------

    def _values(self, ids: tuple[int, ...] | list[int], ph: Create2Physical | None = None) -> oi.Create2Sensors:
        if ph is None:
            ph = self.body.physical()
        left, right = ph.left_encoder_counts, ph.right_encoder_counts
        key = tuple(ids)
        wanted = self._wanted.get(key)
        if wanted is None:
            wanted = self._wanted[key] = frozenset(oi.expand_ids(key))
        distance = angle = 0
        if 19 in wanted:  # mm since the last request of packet 19, saturated to int16
            if self._dist_ref is not None:
                dl, dr = left - self._dist_ref[0], right - self._dist_ref[1]
                distance = max(-32768, min(32767, round(0.5 * (dl + dr) * oi.MM_PER_COUNT)))
            self._dist_ref = (left, right)
        if 20 in wanted:  # degrees since the last request, CCW positive (Spec p.27)
            if self._angle_ref is not None:
                dl, dr = left - self._angle_ref[0], right - self._angle_ref[1]
                rad = (dr - dl) * oi.MM_PER_COUNT / self.wheel_base_mm
                angle = max(-32768, min(32767, round(math.degrees(rad))))
            self._angle_ref = (left, right)
        bumps = (
            int(ph.bump_right) | int(ph.bump_left) << 1 | int(ph.wheel_drop_right) << 2 | int(ph.wheel_drop_left) << 3
        )
        cs = ph.cliff_signals
        lb = ph.light_bump_signals
        return _new_record(  # Create2Sensors(...) without its keyword-capable __new__: the same tuple
            oi.Create2Sensors,
            (
                bumps,  # 7
                int(ph.wall),  # 8
                int(ph.cliff_left),  # 9
                int(ph.cliff_front_left),  # 10
                int(ph.cliff_front_right),  # 11
                int(ph.cliff_right),  # 12
                0,  # 13 virtual wall
                0,  # 14 wheel overcurrents
                0,  # 15 dirt detect
                0,  # 16 unused
                0,  # 17 IR omni
                0,  # 18 buttons
                distance,  # 19
                angle,  # 20
                ph.charging_state,  # 21
                ph.voltage_mv,  # 22
                ph.current_ma,  # 23
                ph.temperature_c,  # 24
                ph.battery_charge_mah,  # 25
                ph.battery_capacity_mah,  # 26
                ph.wall_signal,  # 27
                cs[0],  # 28
                cs[1],  # 29
                cs[2],  # 30
                cs[3],  # 31
                0,  # 32
                0,  # 33
                ph.charging_sources,  # 34
                int(self.mode),  # 35
                self.song_number,  # 36
                int(self._t_s < self._song_end_t_s),  # 37
                len(self._stream_ids) if self._stream_on else 0,  # 38
                self.requested_velocity_mmps,  # 39
                self.requested_radius_mm,  # 40
                self.requested_right_mmps,  # 41
                self.requested_left_mmps,  # 42
                oi.wrap_int16(left),  # 43
                oi.wrap_int16(right),  # 44
                ph.light_bumper,  # 45
                lb[0],  # 46
                lb[1],  # 47
                lb[2],  # 48
                lb[3],  # 49
                lb[4],  # 50
                lb[5],  # 51
                0,  # 52 IR left
                0,  # 53 IR right
                ph.left_motor_current_ma,  # 54
                ph.right_motor_current_ma,  # 55
                0,  # 56 main brush
                0,  # 57 side brush
                ph.stasis,  # 58
            ),
        )

    def stats(self) -> dict[str, int]:
        return {
            "frames_sent": self.frames_sent,
            "frames_overrun": self.frames_overrun,
            "commands": self.commands,
            "commands_ignored": self.commands_ignored,
            "unknown_bytes": self.unknown_bytes,
            "safety_trips": self.safety_trips,
        }


def _unpack_hh(data: bytes) -> tuple[int, int]:
    a = int.from_bytes(data[0:2], "big", signed=True)
    b = int.from_bytes(data[2:4], "big", signed=True)
    return a, b


# ---------------------------------------------------------------------------------------------
# A small kinematic body
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class StandaloneBodyConfig:
    """Parameters of :class:`StandaloneBody`."""

    wheel_base_mm: float = oi.WHEEL_BASE_MM
    max_wheel_speed_mmps: float = 500.0  # reached at PWM 255 (no load)
    motor_time_constant_ms: float = 60.0  # first-order lag from command to wheel speed
    battery_voltage_mv: int = 16000
    battery_current_ma: int = -800
    battery_charge_mah: int = 2500
    battery_capacity_mah: int = 2696


class StandaloneBody:
    """A differential-drive Create 2 body with first-order motor lag, lazily integrated.

    Time comes from ``clock()`` (seconds): every call first integrates up to ``clock()``. Wheel
    speed follows the command with time constant τ (exact solution of dv/dt = (v_cmd − v)/τ); a
    PWM value p maps to p/255 · 500 mm/s. Encoder counts are cumulative (unwrapped) and count in
    the direction the wheel turns. ``x_m``, ``y_m``, ``theta_rad`` are the true pose.
    ``set_faults(bump_left=True, cliff_front_left=True, ...)`` overrides fields of
    :class:`Create2Physical` until cleared with ``set_faults()``.
    """

    def __init__(self, clock: Callable[[], float], config: StandaloneBodyConfig = StandaloneBodyConfig()) -> None:
        self.clock = clock
        self.config = config
        self._t_s = clock()
        self.v_cmd_mmps = [0.0, 0.0]  # right, left
        self.v_mmps = [0.0, 0.0]
        self._dist_mm = [0.0, 0.0]
        self.x_m = 0.0
        self.y_m = 0.0
        self.theta_rad = 0.0
        self._faults: dict[str, Any] = {}  # Create2Physical field -> value (bool, int or tuple by field)

    def _integrate(self) -> None:
        t = self.clock()
        dt = t - self._t_s
        if dt <= 0:
            return
        self._t_s = t
        tau = self.config.motor_time_constant_ms / 1000.0
        decay = math.exp(-dt / tau) if tau > 0 else 0.0
        d = [0.0, 0.0]
        for k in range(2):
            v0, vc = self.v_mmps[k], self.v_cmd_mmps[k]
            d[k] = vc * dt + (v0 - vc) * tau * (1.0 - decay)  # ∫ v dt of the first-order response
            self.v_mmps[k] = vc + (v0 - vc) * decay
            self._dist_mm[k] += d[k]
        d_center_m = 0.5 * (d[0] + d[1]) / 1000.0
        d_theta = (d[0] - d[1]) / self.config.wheel_base_mm
        mid = self.theta_rad + 0.5 * d_theta
        self.x_m += d_center_m * math.cos(mid)
        self.y_m += d_center_m * math.sin(mid)
        self.theta_rad += d_theta

    def drive_pwm(self, right_pwm: int, left_pwm: int) -> None:
        self._integrate()
        scale = self.config.max_wheel_speed_mmps / oi.MAX_PWM
        self.v_cmd_mmps = [oi.clamp_pwm(right_pwm) * scale, oi.clamp_pwm(left_pwm) * scale]

    def drive_direct(self, right_mmps: int, left_mmps: int) -> None:
        self._integrate()
        self.v_cmd_mmps = [float(oi.clamp_velocity(right_mmps)), float(oi.clamp_velocity(left_mmps))]

    def set_faults(self, **fields: object) -> None:
        """Override :class:`Create2Physical` fields (bumps, cliffs, wheel drops...); none clears."""
        self._faults = dict(fields)

    def physical(self) -> Create2Physical:
        self._integrate()
        c = self.config
        ph = Create2Physical(
            left_encoder_counts=int(round(self._dist_mm[1] / oi.MM_PER_COUNT)),
            right_encoder_counts=int(round(self._dist_mm[0] / oi.MM_PER_COUNT)),
            voltage_mv=c.battery_voltage_mv,
            current_ma=c.battery_current_ma,
            battery_charge_mah=c.battery_charge_mah,
            battery_capacity_mah=c.battery_capacity_mah,
            left_motor_current_ma=int(abs(self.v_mmps[1]) * 0.4),
            right_motor_current_ma=int(abs(self.v_mmps[0]) * 0.4),
            stasis=int(self.v_mmps[0] + self.v_mmps[1] > 20.0),
        )
        if self._faults:
            ph = dataclasses.replace(ph, **self._faults)
        return ph
