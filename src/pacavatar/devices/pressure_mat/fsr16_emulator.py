"""An FSR16 mattress board that speaks the exact bytes of boards.md, fed by a pressure source.

Wire it to the real driver in memory (deterministic under a ``SimClock``)::

    emu = FSR16Emulator(patient)                      # patient.counts(t_s) -> (16,) uint16
    mat = FSR16Mat(MemoryPort(emu, clock.now), clock=clock)

or on a pseudo-terminal (``PtyEmulator(emu)``, the driver opens ``.path``).
"""

from __future__ import annotations

import struct

import numpy as np

from pacavatar.devices.boards_codec import (
    BOARD_TIME_MOD,
    FSR16_ACCEPTS,
    RATE_MAX_HZ,
    RATE_MIN_HZ,
    ErrorCode,
    Frame,
    FrameType,
    SetRate,
    Start,
    Stop,
)
from pacavatar.devices.boards_emulator import BoardEmulator
from pacavatar.devices.pressure_mat.body import PressureSource

__all__ = ["FSR16Emulator"]

_SAMPLE_TYPE = int(FrameType.SAMPLE)

_SAMPLE = struct.Struct("<I16H")
_BOARD_TIME = struct.Struct("<I")
_U16LE = np.dtype("<u2")
ADC_MAX = 4095  # 12-bit ADC: a count saturates there
_ADC_MAX_HIGH_BYTE = ADC_MAX >> 8  # a little-endian count <= 4095 has its high byte <= 0x0F


def adc_counts(values) -> list[int]:
    """The 16 counts a 12-bit ADC reports for ``values``: integers clipped to 0..4095."""
    a = np.asarray(values)
    if a.shape != (16,):
        raise ValueError(f"a pressure source gives 16 counts, got shape {a.shape}")
    if a.dtype == np.uint16:
        counts = a.tolist()
        if max(counts) <= ADC_MAX:  # the common case, without numpy's slower clip
            return counts
    return np.clip(a, 0, ADC_MAX).astype(np.uint16).tolist()


def sample_payload(board_time_us: int, values) -> bytes:
    """The SAMPLE payload (u32 board time, 16 u16 counts, little-endian) for ``values`` as the
    ADC reports them (``adc_counts``). The common case, 16 uint16 counts none above 4095, is
    the array's own bytes after the time (its high bytes tell the saturation, without numpy's
    ``max``); anything else goes through ``adc_counts``. The same bytes either way."""
    if type(values) is np.ndarray and values.dtype == _U16LE and values.shape == (16,):
        counts = values.tobytes()
        if max(counts[1::2]) <= _ADC_MAX_HIGH_BYTE:
            return _BOARD_TIME.pack(board_time_us) + counts
    return _SAMPLE.pack(board_time_us, *adc_counts(values))


class FSR16Emulator(BoardEmulator):
    """The FSR16 board: answers GET_INFO/SET_RATE/START/STOP (ERROR codes 1-4 for bad frames),
    and after START streams one SAMPLE frame every ``1/rate`` s of the emulator's clock.

    SAMPLE ``k`` after START at ``t0`` is taken at ``t0 + k/rate`` (integer µs); its board time is
    ``(board_time0_us + t_us) mod 2**32`` so the u32 wraps (start near 2**32 to test the wrap).
    Counts come from ``source.counts(t_s)``, clipped to 0..4095 as the ADC saturates.
    """

    board = "fsr16"
    accepts = FSR16_ACCEPTS
    DEFAULT_RATE_HZ = 100

    def __init__(self, source: PressureSource, board_time0_us: int = 0) -> None:
        super().__init__()
        self.source = source
        self.board_time0_us = board_time0_us
        self.rate_hz = self.DEFAULT_RATE_HZ
        self.streaming = False
        self.samples_sent = 0
        self._period_us = round(1e6 / self.rate_hz)
        self._next_us = 0

    def reset_state(self) -> None:
        self.rate_hz = self.DEFAULT_RATE_HZ
        self._period_us = round(1e6 / self.rate_hz)
        self.streaming = False

    def info_fields(self) -> dict:
        return {"board": "fsr16", "fw": self.fw, "channels": 16, "adc_bits": 12, "rate_hz": self.rate_hz}

    def act(self, frame: Frame, t_s: float) -> ErrorCode | None:
        t_us = round(t_s * 1e6)
        if isinstance(frame, SetRate):
            if not RATE_MIN_HZ <= frame.rate_hz <= RATE_MAX_HZ:
                return ErrorCode.OUT_OF_RANGE
            self.rate_hz = frame.rate_hz
            self._period_us = round(1e6 / frame.rate_hz)
            if self.streaming:  # the timer is re-armed at the new period
                self._next_us = t_us + self._period_us
        elif isinstance(frame, Start):
            if not self.streaming:
                self.streaming = True
                self._next_us = t_us + self._period_us
        elif isinstance(frame, Stop):
            self.streaming = False
        return None

    def advance(self, t_s: float) -> None:
        if not self.streaming:
            return
        t_us = round(t_s * 1e6)
        sample_us = self._next_us
        if sample_us > t_us:
            return
        counts_at = self.source.counts
        send = self.send_streamed
        while sample_us <= t_us:
            board_us = (self.board_time0_us + sample_us) % BOARD_TIME_MOD
            send(_SAMPLE_TYPE, sample_payload(board_us, counts_at(sample_us * 1e-6)))
            self.samples_sent += 1
            sample_us += self._period_us
            self._next_us = sample_us
