"""What the FSR16 and VIB8 emulators share: a board that answers every host frame (boards.md).

A board emulator follows the Emulator protocol of ``transport.py`` (``receive(data, t_s)`` for
bytes from the host, ``poll(t_s)`` for bytes the board sent by ``t_s``). It is pure: no I/O, no
threads, no wall clock; its time is the ``t_s`` it is given, so under a ``SimClock`` it is
deterministic. Subclasses say which frame types they act on and what acting means.

Fault hooks for tests live in :class:`BoardFaults` (``emulator.faults``), plus :meth:`inject` and
:meth:`reboot`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from pacavatar.devices.boards_codec import (
    DROP_TO_ERROR_CODE,
    Ack,
    ErrorCode,
    ErrorFrame,
    Frame,
    FrameError,
    GetInfo,
    Info,
    StreamDecoder,
    encode_frame,
    encode_raw,
)

__all__ = ["BoardEmulator", "BoardFaults"]


@dataclass
class BoardFaults:
    """Faults a test can switch on (mutable on purpose: tests flip them while a session runs).

    * ``mute``: the board keeps running but nothing reaches the host and host bytes are ignored
      (cable half out, board hung). Frames it "sends" meanwhile still use up seq numbers.
    * ``info_override``: the INFO JSON object sent instead of the board's own (identity tests).
    * ``error_next``: ERROR codes to answer the next host frames with, instead of acting on them.
    * ``drop_answers``: swallow this many of the next answers (INFO/ACK/ERROR); seq still advances.
    * ``skip_samples``: do not send this many of the next SAMPLE frames; seq still advances.
    * ``corrupt_frames``: flip one bit in each of the next this-many frames sent.
    """

    mute: bool = False
    info_override: dict | None = None
    error_next: list[int] = field(default_factory=list)
    drop_answers: int = 0
    skip_samples: int = 0
    corrupt_frames: int = 0


class BoardEmulator:
    """A board on the protocol of boards.md. Subclasses set ``board``/``accepts`` and override
    :meth:`info_fields`, :meth:`act` (return an :class:`ErrorCode` to refuse, None to ACK) and
    :meth:`advance` (produce what the board sends by itself up to ``t_s``)."""

    board = "board"
    accepts: frozenset[int] = frozenset()
    fw = "1.0.0"

    def __init__(self) -> None:
        self.faults = BoardFaults()
        self._decoder = StreamDecoder(self.accepts, on_drop=self._on_drop)
        self._out = bytearray()
        self._seq = 0
        self.received: list[Frame] = []
        """Every intact host frame the board got, oldest first (tests read it)."""
        self.errors_sent: list[tuple[int, int]] = []
        """(code, offending seq) of every ERROR the board answered with."""

    # --- Emulator protocol ---------------------------------------------------------------------

    def receive(self, data: bytes, t_s: float) -> None:
        self.advance(t_s)  # what the board sent before these bytes arrived comes first
        if self.faults.mute:
            return
        for frame in self._decoder.feed(data):
            self.received.append(frame)
            self._handle(frame, t_s)

    def poll(self, t_s: float) -> bytes:
        self.advance(t_s)
        if not self._out:
            return b""
        out = bytes(self._out)
        self._out.clear()
        return out

    # --- test hooks ----------------------------------------------------------------------------

    def inject(self, data: bytes) -> None:
        """Raw bytes the host will read next, as if the board had sent them (line noise)."""
        self._out += data

    def reboot(self) -> None:
        """Power-cycle: seq back to 0, partial input forgotten, subclass state reset."""
        self._seq = 0
        self._decoder.resync()
        self._out.clear()
        self.reset_state()

    @property
    def decoder_counts(self) -> dict[str, int]:
        """What the board's own decoder saw of the host's frames (ok/dropped/lost)."""
        return self._decoder.counts()

    # --- for subclasses ------------------------------------------------------------------------

    def info_fields(self) -> dict:
        return {"board": self.board, "fw": self.fw}

    def act(self, frame: Frame, t_s: float) -> ErrorCode | None:
        return None

    def advance(self, t_s: float) -> None:
        pass

    def reset_state(self) -> None:
        pass

    def send(self, cls: type[Frame], *fields, answer: bool = False) -> None:
        """Send one frame of type ``cls`` with the board's next seq (faults applied)."""
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        faults = self.faults
        if faults.mute:
            return
        if answer and faults.drop_answers > 0:
            faults.drop_answers -= 1
            return
        wire = encode_frame(cls(seq, *fields))
        if faults.corrupt_frames > 0:
            faults.corrupt_frames -= 1
            damaged = bytearray(wire)
            damaged[len(damaged) // 2] ^= 0x04
            wire = bytes(damaged)
        self._out += wire

    def send_streamed(self, frame_type: int, payload: bytes) -> None:
        """Send a streamed frame (type and payload bytes) with the board's next seq (hot path:
        no typed frame is built; faults applied, ``skip_samples`` included)."""
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        faults = self.faults
        if faults.mute:
            return
        if faults.skip_samples > 0:
            faults.skip_samples -= 1
            return
        wire = encode_raw(frame_type, seq, payload)
        if faults.corrupt_frames > 0:
            faults.corrupt_frames -= 1
            damaged = bytearray(wire)
            damaged[len(damaged) // 2] ^= 0x04
            wire = bytes(damaged)
        self._out += wire

    # --- internals -----------------------------------------------------------------------------

    def _on_drop(self, err: FrameError) -> None:
        # boards.md: every host -> board frame is answered, a damaged one by ERROR
        code = DROP_TO_ERROR_CODE[err.reason]
        self._error(code, err.seq if err.seq is not None else 0)

    def _error(self, code: int, seq: int) -> None:
        self.errors_sent.append((int(code), seq))
        self.send(ErrorFrame, int(code), seq, answer=True)

    def _handle(self, frame: Frame, t_s: float) -> None:
        faults = self.faults
        if faults.error_next:
            self._error(faults.error_next.pop(0), frame.seq)
            return
        if isinstance(frame, GetInfo):
            fields = faults.info_override if faults.info_override is not None else self.info_fields()
            self.send(Info, json.dumps(fields, separators=(",", ":")), answer=True)
            return
        code = self.act(frame, t_s)
        if code is None:
            self.send(Ack, frame.seq, answer=True)
        else:
            self._error(code, frame.seq)
