"""Host driver of the FSR16 mattress board (boards.md): 16 FSRs streamed as SAMPLE frames.

    mat = FSR16Mat("/dev/ttyACM0")                      # or any pyserial URL, or a MemoryPort
    mat.connect()                                       # GET_INFO, SET_RATE, START (each answered)
    frames = mat.read()                                 # non-blocking: PressureFrames since last call
    mat.disconnect()                                    # STOP

``read()`` never raises: when the port vanishes it emits ``mat.port_lost``, retries with an
exponential backoff on the driver's clock, re-runs the handshake (pipelined, without blocking) and
emits ``mat.reconnected`` when the board streams again.

Time: each frame's ``t_s`` is its board time mapped onto the driver's clock. The board time (u32 µs)
is unwrapped; the offset host − board is the smallest seen (the frame that waited least in
transit), let rise by at most 100 ppm of elapsed board time so a slow board clock is followed.
So ``t_s`` never exceeds the time the frame was read and is non-decreasing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from pacavatar.clock import Clock, WallClock
from pacavatar.devices.base import DeviceError
from pacavatar.devices.boards_codec import (
    BOARD_TIME_MOD,
    RATE_MAX_HZ,
    RATE_MIN_HZ,
    SEQ_MOD,
    Ack,
    ErrorFrame,
    GetInfo,
    Info,
    Sample,
    SetRate,
    Start,
    Stop,
)
from pacavatar.devices.boards_link import BoardConnection, BoardLink, LinkState, check_link_config, link_from_config
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.devices.transport import SerialLike
from pacavatar.msgs import PressureFrame

__all__ = ["FSR16Config", "FSR16Mat"]

log = logging.getLogger(__name__)

DRIFT_FOLLOW_PPM = 100.0


@dataclass(frozen=True, slots=True)
class FSR16Config:
    """Settings of the FSR16 mattress driver.

    ``port`` is for configs and factories (``FSR16Mat(cfg.port, cfg)``); the constructor's
    ``port`` argument is the one used. Empty means the session wires an emulator in memory.
    """

    port: str = ""
    baudrate: int = 115200
    rate_hz: int = 100
    answer_timeout_ms: int = 300
    answer_retries: int = 1
    silence_timeout_ms: int = 500
    reconnect_backoff_ms: int = 100
    reconnect_backoff_max_ms: int = 2000

    def __post_init__(self) -> None:
        if not RATE_MIN_HZ <= self.rate_hz <= RATE_MAX_HZ:
            raise ValueError(f"FSR16 rate_hz must be {RATE_MIN_HZ}..{RATE_MAX_HZ}, got {self.rate_hz}")
        check_link_config(self, "FSR16Config")


class FSR16Mat(PressureMat):
    """The FSR16 board over a serial port (path, pyserial URL or serial-like object)."""

    def __init__(self, port: str | SerialLike, config: FSR16Config = FSR16Config(), clock: Clock | None = None) -> None:
        super().__init__()
        self.config = config
        self.clock: Clock = clock if clock is not None else WallClock()
        self._link = link_from_config(port, config, "mattress (FSR16)")
        self._conn = BoardConnection(self._link, config, kind="mat", name="mattress", emit=self._emit)
        self._info: dict = {}
        self._start_seq = -1
        # counters (only grow; the connection's are in self._conn)
        self._samples = 0
        self._board_errors = 0
        # time and seq unwrapping
        self._raw_board_us: int | None = None
        self._board_us = 0  # unwrapped board time of the last frame
        self._board_epoch_us = 0  # added after a reconnect so board time stays increasing
        self._offset_s: float | None = None
        self._last_t_s = float("-inf")
        self._raw_seq: int | None = None
        self._seq = -1

    # --- lifecycle -----------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the port, check the board is an FSR16, set the rate and start streaming.

        Raises :class:`DeviceTimeout` / :class:`DeviceError` (naming the mattress) when the board
        does not answer, answers with ERROR, or is not an FSR16.
        """
        now = self.clock.now()
        if self._conn.connect(now, self._handshake):
            self._rebase(now)
            log.info("mattress connected on %s: %s", self._link.port_name, self._info)

    def _handshake(self, link: BoardLink) -> None:
        info = link.request(GetInfo, name="GET_INFO")
        assert isinstance(info, Info)
        self._info = link.check_info(info, "fsr16")
        link.request(SetRate, self.config.rate_hz, name=f"SET_RATE {self.config.rate_hz} Hz")
        link.request(Start, name="START")
        link.backlog = [f for f in link.backlog if isinstance(f, Sample)]

    def disconnect(self) -> None:
        """STOP the stream and release the port. Idempotent; never raises."""
        self._conn.disconnect(lambda link: link.request(Stop, name="STOP"))

    # --- reading -------------------------------------------------------------------------------

    def read(self) -> list[PressureFrame]:
        """PressureFrames received since the last call, oldest first. Non-blocking; never raises."""
        conn = self._conn
        state = conn.state
        if state == LinkState.CLOSED:
            return []
        now = self.clock.now()
        if state == LinkState.LOST:
            if conn.due(now) and conn.try_reconnect(now, self._send_handshake):
                self._rebase(now)
            return []
        try:
            frames = self._link.read_frames()
        except OSError as exc:
            conn.lose(now, f"read failed: {exc}")
            return []
        out: list[PressureFrame] = []
        if frames:
            conn.received(now)
            samples = [f for f in frames if type(f) is Sample]
            if len(samples) != len(frames):  # answers and errors, in the order they came
                for f in frames:
                    if type(f) is not Sample:
                        self._control_frame(f, now)
            if samples:
                out = self._to_pressure_frames(samples, now)
        state = conn.state
        if state == LinkState.HANDSHAKE:
            if conn.handshake_overdue(now):
                conn.lose(now, "no answer to the reconnect handshake")
        elif state == LinkState.UP and conn.silent_ms(now) > self.config.silence_timeout_ms:
            conn.lose(now, f"no data for {self.config.silence_timeout_ms} ms")
        return out

    def _control_frame(self, f, now: float) -> None:
        conn = self._conn
        in_handshake = conn.state == LinkState.HANDSHAKE
        if isinstance(f, ErrorFrame):
            self._board_errors += 1
            self._emit(now, "mat.board_error", f"board answered ERROR {f.code} to seq {f.offending_seq}", code=f.code)
            if in_handshake:
                conn.lose(now, f"board refused the reconnect handshake (ERROR {f.code})")
        elif isinstance(f, Info) and in_handshake:
            try:
                self._info = self._link.check_info(f, "fsr16")
            except DeviceError as exc:
                conn.lose(now, str(exc))
        elif isinstance(f, Ack) and in_handshake and f.acked_seq == self._start_seq:
            conn.reconnected(now, f"mattress streaming again on {self._link.port_name}")

    def _to_pressure_frames(self, samples: list[Sample], now: float) -> list[PressureFrame]:
        # unwrap the u32 board time and the u8 seq
        board_us, seq = self._board_us, self._seq
        raw_board_us, raw_seq = self._raw_board_us, self._raw_seq
        unwrapped: list[int] = []
        seqs: list[int] = []
        for s in samples:
            if raw_board_us is None:  # first frame of this connection
                board_us = max(board_us + 1, self._board_epoch_us) if self._samples else s.board_time_us
                seq += 1
            else:
                board_us += (s.board_time_us - raw_board_us) % BOARD_TIME_MOD
                seq += (s.seq - raw_seq) % SEQ_MOD  # type: ignore[operator]
            raw_board_us = s.board_time_us
            raw_seq = s.seq
            unwrapped.append(board_us)
            seqs.append(seq)
        self._board_us, self._seq = board_us, seq
        self._raw_board_us, self._raw_seq = raw_board_us, raw_seq
        # offset host - board: the smallest seen, allowed to rise by DRIFT_FOLLOW_PPM
        candidate = now - board_us * 1e-6
        offset = self._offset_s
        if offset is None or candidate < offset:
            offset = candidate
        out: list[PressureFrame] = []
        last_t = self._last_t_s
        for s, b_us, seq in zip(samples, unwrapped, seqs):
            t_s = b_us * 1e-6 + offset
            if t_s < last_t:
                t_s = last_t
            last_t = t_s
            out.append(PressureFrame(t_s, seq, s.counts, b_us))
        if self._samples:
            span_s = (board_us - unwrapped[0]) * 1e-6 + 1.0 / self.config.rate_hz
            offset = offset + span_s * DRIFT_FOLLOW_PPM * 1e-6
        self._offset_s = offset
        self._last_t_s = last_t
        self._samples += len(samples)
        return out

    # --- losing and finding the board again ----------------------------------------------------

    def _send_handshake(self, link: BoardLink) -> None:
        """The reconnect handshake, pipelined: ``read()`` checks the answers as they arrive."""
        link.send(GetInfo)
        link.send(SetRate, self.config.rate_hz)
        self._start_seq = link.send(Start)

    def _rebase(self, now: float) -> None:
        """A new connection: the board may have rebooted, so board time, seq and offset restart
        (board time and seq continue from where they were, so they still only increase)."""
        if self._raw_board_us is not None:
            gap_us = round((now - self._last_t_s) * 1e6) if self._samples else 0
            self._board_epoch_us = self._board_us + max(gap_us, 1)
        self._raw_board_us = None
        self._raw_seq = None
        self._offset_s = None

    # --- what the mattress is ------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._conn.up

    def identity(self) -> dict:
        """The board's INFO (``board``, ``fw``, ``channels``, ``adc_bits``, ``rate_hz``) and the port."""
        return {**self._info, "port": self._link.port_name}

    def stats(self) -> dict[str, float]:
        """Counters that only grow: frames decoded/dropped/lost, samples, reconnects, ..."""
        c = self._link.counts()
        return {
            "frames_ok": c["ok"],
            "samples": self._samples,
            "dropped": c["dropped"],
            **{k: v for k, v in c.items() if k.startswith("dropped_")},
            "lost": c["lost"],
            "board_errors": self._board_errors,
            **self._conn.stats(),
        }
