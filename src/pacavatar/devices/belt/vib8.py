"""Host driver of the VIB8 belt board (boards.md): 8 vibration motors with a board-side time-to-live.

    belt = VIB8Belt("/dev/ttyACM1")                    # or any pyserial URL, or a MemoryPort
    belt.connect()                                     # GET_INFO, checks board == "vib8"
    sent = belt.send(BeltPattern(t_s, levels, ttl_ms=250))   # SET_VIBRATION, never blocks
    belt.disconnect()                                  # all motors 0, then STOP

``send()`` returns the pattern actually sent (intensities clipped to 0..255, ttl to 1..65535 ms).
It does not wait for the ACK: answers are matched to their seq when the next ``send()`` reads the
port, and ACKs not seen within ``ack_timeout_ms`` are counted as missing (``stats()``), so a slow or
silent board never stalls the control loop. When the port vanishes ``send()`` keeps returning
(``belt.port_lost``), retries with backoff and emits ``belt.reconnected``; meanwhile the board's
own time-to-live stops the motors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from pacavatar.clock import Clock, WallClock
from pacavatar.devices.base import DeviceError
from pacavatar.devices.belt.base import Belt
from pacavatar.devices.belt.sim import clip_pattern
from pacavatar.devices.boards_codec import N_BELT_MOTORS, Ack, ErrorFrame, GetInfo, Info, SetVibration, Start, Stop
from pacavatar.devices.boards_link import BoardConnection, BoardLink, LinkState, check_link_config, link_from_config
from pacavatar.devices.transport import SerialLike
from pacavatar.msgs import BeltPattern

__all__ = ["VIB8Belt", "VIB8Config"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class VIB8Config:
    """Settings of the VIB8 belt driver (``port``: see :class:`FSR16Config`)."""

    port: str = ""
    baudrate: int = 115200
    answer_timeout_ms: int = 300
    answer_retries: int = 1
    ack_timeout_ms: int = 200
    silence_timeout_ms: int = 1000
    reconnect_backoff_ms: int = 100
    reconnect_backoff_max_ms: int = 2000

    def __post_init__(self) -> None:
        check_link_config(self, "VIB8Config", ("ack_timeout_ms",))


class VIB8Belt(Belt):
    """The VIB8 board over a serial port (path, pyserial URL or serial-like object)."""

    def __init__(self, port: str | SerialLike, config: VIB8Config = VIB8Config(), clock: Clock | None = None) -> None:
        super().__init__()
        self.config = config
        self.clock: Clock = clock if clock is not None else WallClock()
        self._link = link_from_config(port, config, "belt (VIB8)")
        self._conn = BoardConnection(self._link, config, kind="belt", name="belt", emit=self._emit)
        self._info: dict = {}
        self._pending: dict[int, float] = {}  # seq of SET_VIBRATION -> host time sent
        self._missing_run = False
        # counters (only grow; the connection's are in self._conn)
        self._sent = 0
        self._unsent = 0
        self._acks = 0
        self._acks_missing = 0
        self._board_errors = 0

    # --- lifecycle -----------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the port and check the board is a VIB8 (:class:`DeviceTimeout`/:class:`DeviceError`)."""
        if self._conn.connect(self.clock.now(), self._handshake):
            log.info("belt connected on %s: %s", self._link.port_name, self._info)

    def _handshake(self, link: BoardLink) -> None:
        info = link.request(GetInfo, name="GET_INFO")
        assert isinstance(info, Info)
        self._info = link.check_info(info, "vib8")

    @staticmethod
    def _goodbye(link: BoardLink) -> None:
        link.send(SetVibration, (0,) * N_BELT_MOTORS, 1)
        link.request(Stop, name="STOP")

    def disconnect(self) -> None:
        """All motors off, then STOP, then release the port. Idempotent; never raises."""
        if self._conn.disconnect(self._goodbye):
            self._pending.clear()

    # --- commands ------------------------------------------------------------------------------

    def send(self, pattern: BeltPattern) -> BeltPattern:
        """Send ``pattern`` as SET_VIBRATION; returns it as sent (clipped). Never blocks or raises."""
        sent = clip_pattern(pattern)
        conn = self._conn
        if conn.state == LinkState.CLOSED:
            self._unsent += 1
            return sent
        now = self.clock.now()
        if conn.due(now):
            conn.try_reconnect(now, lambda link: link.send(GetInfo))
        if conn.state == LinkState.LOST:
            self._unsent += 1
            return sent
        try:
            seq = self._link.send(SetVibration, tuple(sent.intensities.tolist()), sent.ttl_ms)
        except OSError as exc:
            self._lose(now, f"write failed: {exc}")
            self._unsent += 1
            return sent
        self._pending[seq] = now
        self._sent += 1
        self._service(now)
        return sent

    def ping(self) -> bool:
        """Probe the board with START (no effect on the motors): True if it ACKs within the timeout."""
        if self._conn.state not in (LinkState.UP, LinkState.HANDSHAKE) or not self._link.is_open:
            return False
        try:
            self._link.request(Start, name="START (ping)")
        except DeviceError as exc:
            log.info("belt ping failed: %s", exc)
            return False
        return True

    # --- answers -------------------------------------------------------------------------------

    def _service(self, now: float) -> None:
        conn = self._conn
        try:
            frames = self._link.read_frames()
        except OSError as exc:
            self._lose(now, f"read failed: {exc}")
            return
        if frames:
            conn.received(now)
        acked = False
        for f in frames:
            if isinstance(f, Ack):
                if self._pending.pop(f.acked_seq, None) is not None:
                    self._acks += 1
                    acked = True
            elif isinstance(f, ErrorFrame):
                self._pending.pop(f.offending_seq, None)
                self._board_errors += 1
                self._emit(
                    now, "belt.board_error", f"board answered ERROR {f.code} to seq {f.offending_seq}", code=f.code
                )
            elif isinstance(f, Info) and conn.state == LinkState.HANDSHAKE:
                try:
                    self._info = self._link.check_info(f, "vib8")
                except DeviceError as exc:
                    self._lose(now, str(exc))
                    return
                conn.reconnected(now, f"belt answering again on {self._link.port_name}")
        # ACKs not seen in time are missing (counted, never waited for)
        limit_s = self.config.ack_timeout_ms / 1000.0
        late = [seq for seq, t in self._pending.items() if now - t > limit_s]
        for seq in late:
            del self._pending[seq]
        if late:
            self._acks_missing += len(late)
            if not self._missing_run:  # one event per run of missing ACKs, not one per ACK
                self._missing_run = True
                self._emit(
                    now, "belt.ack_missing", f"{len(late)} SET_VIBRATION without ACK in {self.config.ack_timeout_ms} ms"
                )
        elif acked:
            self._missing_run = False
        if conn.handshake_overdue(now):
            self._lose(now, "no INFO after reconnecting")
        elif late and conn.silent_ms(now) > self.config.silence_timeout_ms:
            self._lose(now, f"no answer for {self.config.silence_timeout_ms} ms")

    def _lose(self, now: float, detail: str) -> None:
        self._pending.clear()  # their ACKs will not come
        self._conn.lose(now, detail)

    # --- what the belt is ----------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._conn.up

    def identity(self) -> dict:
        """The board's INFO (``board``, ``fw``, ``channels``) and the port."""
        return {**self._info, "port": self._link.port_name}

    def stats(self) -> dict[str, float]:
        """Counters that only grow: patterns sent/unsent, ACKs seen/missing, board errors, ..."""
        c = self._link.counts()
        return {
            "sent": self._sent,
            "unsent": self._unsent,
            "acks": self._acks,
            "acks_missing": self._acks_missing,
            "board_errors": self._board_errors,
            "frames_ok": c["ok"],
            "dropped": c["dropped"],
            **{k: v for k, v in c.items() if k.startswith("dropped_")},
            "lost": c["lost"],
            **self._conn.stats(),
        }
