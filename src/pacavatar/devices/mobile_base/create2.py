"""The real iRobot Create 2 driver: ``Create2Base(port, Create2Config(), clock)``.

::

    base = Create2Base("/dev/ttyUSB0")          # or any pyserial URL, or a serial-like object
    base.connect()                               # Start, Safe, Stream; waits for the first frame
    states = base.read()                         # BaseStates decoded since the last call
    sent = base.drive_pwm(WheelCommand(t, seq, right_pwm=120, left_pwm=100))
    base.disconnect()                            # zero drive, pause stream, Start -> Passive

The driver streams sensor packets (148) instead of polling: one frame every 15 ms, framed, length-
and checksum-checked and resynchronised by :class:`~.create2_codec.StreamDecoder`. It reports
bumps, cliffs, wheel drops and the Safe -> Passive fall of packet 35 as events; it never stops
the robot by itself (that is the safety layer's job). A vanished port (USB cable pulled) does not
raise out of ``read()`` / ``drive_pwm()``: the driver emits ``base.port_lost``, retries the same
URL with exponential backoff, re-initialises and emits ``base.reconnected``.
Facts: ``shared/protocols/create2.md`` (§n below).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pacavatar.clock import WallClock
from pacavatar.devices.backoff import Backoff, check_backoff
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.mobile_base import create2_codec as oi
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.devices.transport import SerialLike, open_port
from pacavatar.msgs import BaseMode, BaseState, WheelCommand

__all__ = ["Create2Base", "Create2Config", "default_stream_packets", "state_events"]

log = logging.getLogger(__name__)

STREAM_115200 = (100,)
"""Group 100 (all of 7-58): an 84-byte frame, which fits the 172 bytes of 15 ms at 115200 (§5)."""
STREAM_19200 = (7, 9, 10, 11, 12, 35, 43, 44, 22, 25)
"""At 19200 only ~28 bytes fit in 15 ms (§5): bumps/drops, the four cliffs, mode, both encoders,
voltage and charge = a 27-byte frame."""


def default_stream_packets(baud: int) -> tuple[int, ...]:
    """The stream list the driver requests at ``baud``: the largest useful one that fits 15 ms."""
    if oi.stream_fits(STREAM_115200, baud):
        return STREAM_115200
    if oi.stream_fits(STREAM_19200, baud):
        return STREAM_19200
    return (7, 35)  # bumps/wheel drops and mode: 7 bytes, fits down to 4800 baud


@dataclass(frozen=True, slots=True)
class Create2Config:
    """Settings of :class:`Create2Base` (defaults work against the emulator and a real robot)."""

    port: str = "/dev/ttyUSB0"  # path or pyserial URL; the constructor's ``port`` argument wins
    baud: int = 115200  # 115200 by default, 19200 after the BRC / button procedure (§1)
    stream_packets: tuple[int, ...] = ()  # () = default_stream_packets(baud)
    mode: str = "safe"  # "safe" | "full": the mode connect() puts the robot in (§2)
    first_frame_timeout_ms: int = 1000  # per connect attempt
    connect_attempts: int = 3  # Start + mode + Stream are re-sent this many times
    mode_retry_ms: int = 100  # re-send the mode command while frames still show another mode
    write_timeout_ms: int = 1000
    reconnect_backoff_ms: int = 100
    reconnect_backoff_max_ms: int = 5000
    reconnect_first_frame_timeout_ms: int = 300  # a reconnect attempt waits this long for a frame
    stream_period_ms: float = 15.0  # §5
    beep_song: int = 4  # song slot the beep() helper overwrites

    def __post_init__(self) -> None:
        if self.mode not in ("safe", "full"):
            raise ValueError(f"Create2Config.mode must be 'safe' or 'full', got {self.mode!r}")
        if self.baud not in oi.BAUD_CODES.values():
            raise ValueError(f"unsupported baud {self.baud}")
        ids = self.stream_ids()
        for i in ids:
            oi.packet_size(i)
        if not oi.stream_fits(ids, self.baud, self.stream_period_ms):
            raise ValueError(
                f"stream list {list(ids)} ({oi.frame_length(ids)} bytes per frame) does not fit "
                f"{self.stream_period_ms} ms at {self.baud} baud"
            )
        if 35 not in oi.expand_ids(ids):
            raise ValueError("the stream list must include packet 35 (OI mode): mode falls are events")
        if self.connect_attempts < 1:
            raise ValueError("connect_attempts must be >= 1")
        for name in ("first_frame_timeout_ms", "reconnect_first_frame_timeout_ms", "write_timeout_ms"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0")
        check_backoff("Create2Config", self.reconnect_backoff_ms, self.reconnect_backoff_max_ms)
        if not 0 <= self.beep_song <= 4:
            raise ValueError("beep_song must be a song slot 0..4")

    def stream_ids(self) -> tuple[int, ...]:
        return tuple(self.stream_packets) or default_stream_packets(self.baud)


_STATE_PACKETS = frozenset({7, 9, 10, 11, 12, 22, 23, 25, 26, 35, 41, 42, 43, 44})
"""Packets a BaseState is made of."""

_MODE_BY_NAME = {"safe": BaseMode.SAFE, "full": BaseMode.FULL, "passive": BaseMode.PASSIVE}


class Create2Base(MobileBase):
    """iRobot Create 2 over its Open Interface (see the module docstring)."""

    name = "base"

    def __init__(
        self,
        port: str | SerialLike | None = None,
        config: Create2Config = Create2Config(),
        clock: Callable[[], float] | None = None,
    ) -> None:
        super().__init__()
        self.config = config
        self.port = port if port is not None else config.port
        self._clock = clock if clock is not None else WallClock().now
        self._ids = config.stream_ids()
        self._period_s = config.stream_period_ms / 1000.0
        self._complete = set(oi.expand_ids(self._ids)) >= _STATE_PACKETS
        self._ser: SerialLike | None = None
        self._decoder = oi.StreamDecoder(self._ids)
        self._connected = False
        self._lost = False
        self._initialising = False
        self._backoff = Backoff(config.reconnect_backoff_ms, config.reconnect_backoff_max_ms)
        self._next_attempt_t_s = 0.0
        self._last: BaseState | None = None
        self._last_t_s = float("-inf")
        self._last_sensors: oi.Create2Sensors | None = None
        self._counters = {
            "bytes_read": 0,
            "commands_sent": 0,
            "commands_unsent": 0,
            "commands_while_passive": 0,
            "states": 0,
            "port_lost": 0,
            "reconnects": 0,
            "reconnect_failures": 0,
        }

    # -- lifecycle ------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def port_lost(self) -> bool:
        return self._lost

    def connect(self) -> None:
        """Open the port, Start, Safe/Full, Stream; wait for the first valid frame in that mode.

        Raises :class:`DeviceTimeout` (naming the device and port) if no valid frame in the
        wanted mode arrives within ``first_frame_timeout_ms`` in ``connect_attempts`` tries.
        """
        if self._connected:
            return
        try:
            self._ser = self._open()
        except OSError as exc:
            raise DeviceError(f"{self.name}: cannot open Create 2 port {self._port_desc()}: {exc}") from exc
        try:
            self._initialise(self.config.first_frame_timeout_ms, self.config.connect_attempts)
        except BaseException:
            self._close_quietly()
            raise
        self._connected = True
        self._lost = False
        log.info(
            "%s: Create 2 on %s streaming %s in %s", self.name, self._port_desc(), list(self._ids), self.config.mode
        )

    def disconnect(self) -> None:
        """Zero drive, pause the stream, Start (drops to Passive so it charges); idempotent."""
        if not self._connected:
            return
        self._connected = False
        if self._ser is not None and not self._lost:
            try:
                self._ser.write(oi.encode_drive_pwm(0, 0) + oi.encode_pause_resume(False) + bytes([oi.Opcode.START]))
                flush = getattr(self._ser, "flush", None)
                if flush is not None:
                    flush()
            except OSError as exc:
                log.warning("%s: could not leave the Create 2 stopped in Passive: %s", self.name, exc)
        self._close_quietly()
        self._lost = False

    # -- reading --------------------------------------------------------------------------

    def read(self) -> list[BaseState]:
        """Decode whatever bytes are waiting (non-blocking) into BaseStates, oldest first.

        Each state is stamped by back-dating from now at the 15 ms stream period, never before
        the previous state. While the port is lost, returns ``[]`` and retries the port when the
        backoff allows (one attempt may wait up to ``reconnect_first_frame_timeout_ms``).
        """
        if not self._connected:
            return []
        if self._lost and not self._try_reconnect():
            return []
        assert self._ser is not None
        try:
            data = chunk = self._ser.read(65536)
            while len(chunk) == 65536:  # a backlog of more than ~11 s of frames
                chunk = self._ser.read(65536)
                data += chunk
        except OSError as exc:
            self._port_gone(exc)
            return []
        return self._ingest(data)

    def _ingest(self, data: bytes, flush: bool = False) -> list[BaseState]:
        """Decode ``data``; with ``flush``, a quiet line also releases a held-back frame."""
        self._counters["bytes_read"] += len(data)
        recs = self._decoder.feed(data) if data else []
        if flush and not data and self._decoder.buffered:
            recs = self._decoder.flush()
        if not recs:
            return []
        now = self._clock()
        n = len(recs)
        out: list[BaseState] = []
        for k, rec in enumerate(recs):
            t = max(now - (n - 1 - k) * self._period_s, self._last_t_s)
            st = self._to_state(rec, t)
            self._observe(st, rec)
            out.append(st)
            self._last_t_s = t
        self._counters["states"] += n
        return out

    def _to_state(self, r: oi.Create2Sensors, t_s: float) -> BaseState:
        bumps = r.bumps_wheel_drops
        if (
            self._complete  # every field BaseState needs is in the stream (group 100), so none is None
            and bumps is not None
            and r.oi_mode is not None
            and r.left_encoder_counts is not None
            and r.right_encoder_counts is not None
            and r.voltage_mv is not None
            and r.current_ma is not None
            and r.battery_charge_mah is not None
            and r.battery_capacity_mah is not None
            and r.requested_right_velocity_mmps is not None
            and r.requested_left_velocity_mmps is not None
        ):
            return BaseState(
                t_s,
                r.oi_mode,
                bool(bumps & 0x02),  # packet 7 bit1 bump left (§4)
                bool(bumps & 0x01),  # bit0 bump right
                bool(bumps & 0x08),  # bit3 wheel drop left
                bool(bumps & 0x04),  # bit2 wheel drop right
                (bool(r.cliff_left), bool(r.cliff_front_left), bool(r.cliff_front_right), bool(r.cliff_right)),
                r.left_encoder_counts,
                r.right_encoder_counts,
                r.voltage_mv,
                r.current_ma,
                r.battery_charge_mah,
                r.battery_capacity_mah,
                r.requested_right_velocity_mmps,
                r.requested_left_velocity_mmps,
            )
        prev = self._last
        if bumps is None:
            bumps = (
                0
                if prev is None
                else (
                    int(prev.bump_right)
                    | int(prev.bump_left) << 1
                    | int(prev.wheel_drop_right) << 2
                    | int(prev.wheel_drop_left) << 3
                )
            )

        def pick(value: int | None, previous: int) -> int:
            return previous if value is None else value

        return BaseState(
            t_s=t_s,
            mode=pick(r.oi_mode, prev.mode if prev else int(BaseMode.OFF)),
            bump_left=bool(bumps & 0x02),  # packet 7 bit1 (§4)
            bump_right=bool(bumps & 0x01),  # bit0
            wheel_drop_left=bool(bumps & 0x08),  # bit3
            wheel_drop_right=bool(bumps & 0x04),  # bit2
            cliffs=(
                bool(pick(r.cliff_left, prev.cliffs[0] if prev else 0)),
                bool(pick(r.cliff_front_left, prev.cliffs[1] if prev else 0)),
                bool(pick(r.cliff_front_right, prev.cliffs[2] if prev else 0)),
                bool(pick(r.cliff_right, prev.cliffs[3] if prev else 0)),
            ),
            left_encoder=pick(r.left_encoder_counts, prev.left_encoder if prev else 0),
            right_encoder=pick(r.right_encoder_counts, prev.right_encoder if prev else 0),
            voltage_mv=pick(r.voltage_mv, prev.voltage_mv if prev else 0),
            current_ma=pick(r.current_ma, prev.current_ma if prev else 0),
            battery_charge_mah=pick(r.battery_charge_mah, prev.battery_charge_mah if prev else 0),
            battery_capacity_mah=pick(r.battery_capacity_mah, prev.battery_capacity_mah if prev else 0),
            requested_right_mmps=pick(r.requested_right_velocity_mmps, prev.requested_right_mmps if prev else 0),
            requested_left_mmps=pick(r.requested_left_velocity_mmps, prev.requested_left_mmps if prev else 0),
        )

    def _observe(self, st: BaseState, rec: oi.Create2Sensors) -> None:
        """Events on rising edges and mode changes (the encoder counts go out in the state: the robot
        node integrates them, ``perceive/odometry.py``)."""
        prev = self._last
        if prev is not None and (
            # state_events finds nothing unless something is pressed, off the floor or the mode moved
            st.mode != prev.mode
            or st.bump_left
            or st.bump_right
            or st.wheel_drop_left
            or st.wheel_drop_right
            or any(st.cliffs)
        ):
            for kind, detail, data in state_events(prev, st, rec.charging_sources or 0, self._initialising):
                if kind == "base.mode_fell_to_passive":
                    log.warning("%s: %s", self.name, detail)
                self._emit(st.t_s, kind, detail, **data)
        self._last = st
        self._last_sensors = rec

    # -- commands -------------------------------------------------------------------------

    def drive_pwm(self, cmd: WheelCommand) -> WheelCommand:
        """Drive PWM (146), right wheel first; returns the command actually sent (clamped ±255).

        While the port is lost the command cannot be delivered: it is counted in
        ``commands_unsent`` (``base.port_lost`` was emitted) and the clamped command is returned.
        """
        right, left = oi.clamp_pwm(cmd.right_pwm), oi.clamp_pwm(cmd.left_pwm)
        sent = cmd if (right, left) == (cmd.right_pwm, cmd.left_pwm) else WheelCommand(cmd.t_s, cmd.seq, right, left)
        self._send(oi.encode_drive_pwm_clamped(right, left), motion=(right, left) != (0, 0))
        return sent

    def drive_direct(self, right_mmps: int, left_mmps: int) -> tuple[int, int]:
        """Drive Direct (145), right first; returns the (right, left) mm/s sent (clamped ±500)."""
        right, left = oi.clamp_velocity(right_mmps), oi.clamp_velocity(left_mmps)
        self._send(oi.encode_drive_direct(right, left), motion=(right, left) != (0, 0))
        return right, left

    def drive(self, velocity_mmps: int, radius_mm: int = oi.RADIUS_STRAIGHT) -> tuple[int, int]:
        """Drive (137): velocity ±500 mm/s along radius ±2000 mm (32767 straight, ∓1 in place).

        Returns the (velocity, radius) sent.
        """
        v, r = oi.clamp_velocity(velocity_mmps), oi.clamp_radius(radius_mm)
        self._send(oi.encode_drive(v, r), motion=v != 0)
        return v, r

    def stop(self) -> None:
        """Zero PWM on both wheels at once."""
        self._send(oi.encode_drive_pwm(0, 0), motion=False)

    def set_mode(self, mode: str) -> None:
        """Send Safe, Full or Start (Passive), e.g. for the safety layer after a mode fall."""
        target = _MODE_BY_NAME[mode]
        op = {BaseMode.SAFE: oi.Opcode.SAFE, BaseMode.FULL: oi.Opcode.FULL, BaseMode.PASSIVE: oi.Opcode.START}[target]
        self._send(bytes([op]), motion=False)

    def leds(
        self,
        debris: bool = False,
        spot: bool = False,
        dock: bool = False,
        check_robot: bool = False,
        power_color: int = 0,
        power_intensity: int = 0,
    ) -> None:
        """LEDs (139): for people near the robot (power colour 0 green .. 255 red)."""
        self._send(oi.encode_leds(debris, spot, dock, check_robot, power_color, power_intensity), motion=False)

    def song(self, number: int, notes: Sequence[tuple[int, int]]) -> None:
        """Define song ``number`` (0-4) as (MIDI note 31-127, duration in 1/64 s) pairs (140)."""
        self._send(oi.encode_song(number, notes), motion=False)

    def play(self, number: int) -> None:
        """Play song ``number`` (141; Safe/Full only)."""
        self._send(oi.encode_play(number), motion=False)

    def beep(self, note: int = 72, duration_64ths: int = 16) -> None:
        """A short tone (defines and plays song ``config.beep_song``)."""
        self.song(self.config.beep_song, [(note, duration_64ths)])
        self.play(self.config.beep_song)

    def _send(self, data: bytes, motion: bool) -> None:
        if not self._connected:
            raise DeviceError(f"{self.name}: Create 2 is not connected (call connect() first)")
        if self._lost and not self._try_reconnect():
            self._counters["commands_unsent"] += 1
            return
        assert self._ser is not None
        try:
            self._ser.write(data)
        except OSError as exc:
            self._counters["commands_unsent"] += 1
            self._port_gone(exc)
            return
        self._counters["commands_sent"] += 1
        if motion and self._last is not None and self._last.mode in (BaseMode.PASSIVE, BaseMode.OFF):
            self._counters["commands_while_passive"] += 1  # ignored by the robot (§2)

    # -- reports --------------------------------------------------------------------------

    def latest(self) -> BaseState | None:
        return self._last

    def identity(self) -> dict[str, object]:
        """What this device is, for ``devices probe``."""
        return {
            "device": "iRobot Create 2",
            "driver": type(self).__name__,
            "port": self._port_desc(),
            "baud": self.config.baud,
            "stream_packets": list(self._ids),
            "mode_requested": self.config.mode,
            "firmware": self._decoder.firmware or "",
        }

    def health(self) -> dict[str, object]:
        """Mode, battery and bumpers from the latest frame, for ``devices probe``."""
        st = self._last
        h: dict[str, object] = {"connected": self._connected, "port_lost": self._lost}
        if st is None:
            return h
        cap = st.battery_capacity_mah
        h.update(
            mode=_mode_name(st.mode),
            voltage_mv=st.voltage_mv,
            current_ma=st.current_ma,
            battery_charge_mah=st.battery_charge_mah,
            battery_capacity_mah=cap,
            battery_pct=round(100.0 * st.battery_charge_mah / cap, 1) if cap else None,
            bump_left=st.bump_left,
            bump_right=st.bump_right,
            wheel_drop_left=st.wheel_drop_left,
            wheel_drop_right=st.wheel_drop_right,
            cliffs=st.cliffs,
            frames_ok=self._decoder.frames_ok,
            frames_dropped=self._decoder.frames_dropped,
        )
        return h

    def stats(self) -> dict[str, int]:
        return {**self._decoder.stats(), **self._counters}

    # -- port handling --------------------------------------------------------------------

    def _port_desc(self) -> str:
        return self.port if isinstance(self.port, str) else type(self.port).__name__

    def _open(self) -> SerialLike:
        ser = open_port(self.port, self.config.baud, timeout_s=0.0)
        if hasattr(ser, "write_timeout"):
            ser.write_timeout = self.config.write_timeout_ms / 1000.0
        ser.reset_input_buffer()
        return ser

    def _close_quietly(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None and isinstance(self.port, str):
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - the port may already be gone; shutdown goes on
                pass

    def _initialise(self, timeout_ms: int, attempts: int) -> None:
        """Start, Safe/Full, Stream; wait until a valid frame reports the wanted mode (§2, §5)."""
        assert self._ser is not None
        want = _MODE_BY_NAME[self.config.mode]
        mode_cmd = bytes([oi.Opcode.SAFE if want == BaseMode.SAFE else oi.Opcode.FULL])
        self._decoder.reset()
        self._initialising = True
        try:
            for attempt in range(max(1, attempts)):
                self._ser.write(bytes([oi.Opcode.START]) + mode_cmd + oi.encode_stream(self._ids))
                self._counters["commands_sent"] += 3
                if self._wait_for_mode(want, mode_cmd, timeout_ms / 1000.0):
                    return
                log.warning(
                    "%s: no valid Create 2 frame in %s within %d ms (attempt %d)",
                    self.name,
                    want.name,
                    timeout_ms,
                    attempt + 1,
                )
        finally:
            self._initialising = False
        raise DeviceTimeout(
            f"{self.name}: Create 2 on {self._port_desc()} sent no valid stream frame in "
            f"{want.name} mode within {timeout_ms} ms ({attempts} attempts); "
            "check that the robot is powered and the cable is in its mini-DIN port"
        )

    def _wait_for_mode(self, want: BaseMode, mode_cmd: bytes, timeout_s: float) -> bool:
        assert self._ser is not None
        deadline = time.monotonic() + timeout_s
        last_mode_cmd = time.monotonic()
        old_timeout = getattr(self._ser, "timeout", None)
        try:
            self._ser.timeout = 0.005  # block briefly per read on a real port (MemoryPort ignores it)
        except Exception:  # noqa: BLE001 - a port-like object without a settable timeout just polls
            pass
        try:
            while True:
                data = self._ser.read(4096)
                for st in self._ingest(data, flush=True):  # a lone first frame must not wait
                    if st.mode == want:
                        return True
                now = time.monotonic()
                if self._last is not None and now - last_mode_cmd > self.config.mode_retry_ms / 1000.0:
                    self._ser.write(mode_cmd)  # frames arrive but the mode is not yet right
                    last_mode_cmd = now
                if now > deadline:
                    return False
        finally:
            try:
                self._ser.timeout = old_timeout
            except Exception:  # noqa: BLE001 - as above: restoring is best effort on a port-like object
                pass

    def _port_gone(self, exc: BaseException) -> None:
        now = self._clock()
        log.warning("%s: Create 2 port %s lost: %s", self.name, self._port_desc(), exc)
        self._counters["port_lost"] += 1
        self._emit(now, "base.port_lost", f"port {self._port_desc()} lost: {exc}", port=self._port_desc())
        self._close_quietly()
        self._lost = True
        self._backoff.reset()
        self._next_attempt_t_s = now + self._backoff.next_delay_s()

    def _try_reconnect(self) -> bool:
        """One reconnect attempt if the backoff allows; True when the port is back."""
        now = self._clock()
        if now < self._next_attempt_t_s:
            return False
        try:
            self._ser = self._open()
            self._initialise(self.config.reconnect_first_frame_timeout_ms, 1)
        except (OSError, DeviceTimeout) as exc:
            self._close_quietly()
            self._counters["reconnect_failures"] += 1
            delay_s = self._backoff.next_delay_s()
            self._next_attempt_t_s = self._clock() + delay_s
            log.info(
                "%s: reconnect to %s failed (%s); next try in %.0f ms",
                self.name,
                self._port_desc(),
                exc,
                delay_s * 1000,
            )
            return False
        self._lost = False
        self._counters["reconnects"] += 1
        self._emit(self._clock(), "base.reconnected", f"port {self._port_desc()} back", port=self._port_desc())
        log.info("%s: Create 2 on %s reconnected", self.name, self._port_desc())
        self._backoff.reset()
        return True


def state_events(
    prev: BaseState, st: BaseState, charging_sources: int = 0, ignore_mode: bool = False
) -> list[tuple[str, str, dict]]:
    """(kind, detail, data) of the events between two consecutive BaseStates.

    ``base.bump``, ``base.cliff``, ``base.wheel_drop`` on rising edges;
    ``base.mode_fell_to_passive`` when packet 35 goes from Safe/Full to Passive (§2: motion
    commands are ignored from then on); ``base.mode_changed`` for any other mode change.
    """
    out: list[tuple[str, str, dict]] = []
    if st.any_bump and not prev.any_bump:
        out.append(
            ("base.bump", _sides("bump", st.bump_left, st.bump_right), {"left": st.bump_left, "right": st.bump_right})
        )
    if st.any_cliff and not prev.any_cliff:
        out.append(("base.cliff", f"cliff sensors (L, FL, FR, R) = {st.cliffs}", {"cliffs": st.cliffs}))
    if st.any_wheel_drop and not prev.any_wheel_drop:
        out.append(
            (
                "base.wheel_drop",
                _sides("wheel drop", st.wheel_drop_left, st.wheel_drop_right),
                {"left": st.wheel_drop_left, "right": st.wheel_drop_right},
            )
        )
    if st.mode != prev.mode and not ignore_mode:
        if prev.mode in (BaseMode.SAFE, BaseMode.FULL) and st.mode == BaseMode.PASSIVE:
            why = [w for w, on in (("cliff", st.any_cliff), ("wheel drop", st.any_wheel_drop)) if on]
            if charging_sources:
                why.append("charger")
            reasons = f" ({', '.join(why)})" if why else ""
            detail = f"OI mode fell from {_mode_name(prev.mode)} to passive{reasons}: motion commands are now ignored"
            out.append(("base.mode_fell_to_passive", detail, {"previous": int(prev.mode), "reasons": why}))
        else:
            detail = f"OI mode {_mode_name(prev.mode)} -> {_mode_name(st.mode)}"
            out.append(("base.mode_changed", detail, {"previous": int(prev.mode), "mode": int(st.mode)}))
    return out


def _mode_name(mode: int) -> str:
    try:
        return BaseMode(mode).name.lower()
    except ValueError:
        return f"unknown({mode})"


def _sides(what: str, left: bool, right: bool) -> str:
    side = "both" if left and right else ("left" if left else "right")
    return f"{what} {side}"
