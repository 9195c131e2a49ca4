"""check_pressure_mat on the simulated mattress and on the FSR16 driver against its emulator,
over MemoryPort (lockstep) and over a pseudo-terminal (a real tty, wall clock)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from _fakes import RampSource
from pacavatar.clock import SimClock, WallClock
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.devices.pressure_mat.check import ConformanceError, check_pressure_mat
from pacavatar.devices.pressure_mat.fsr16 import FSR16Config, FSR16Mat
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator
from pacavatar.devices.pressure_mat.sim import SimPressureMat
from pacavatar.devices.transport import MemoryPort, PtyEmulator
from pacavatar.msgs import PressureFrame


def test_sim_mattress_conforms():
    clock = SimClock()
    report = check_pressure_mat(SimPressureMat(RampSource(), clock, rate_hz=100), clock.advance)
    assert report["frames"] == 50


@pytest.mark.parametrize("rate", [10, 100, 200])
def test_driver_over_memory_port_conforms(rate):
    clock = SimClock()
    emu = FSR16Emulator(RampSource(), board_time0_us=2**32 - 200_000)  # wraps during the check
    mat = FSR16Mat(MemoryPort(emu, clock.now), FSR16Config(rate_hz=rate), clock=clock)
    report = check_pressure_mat(mat, clock.advance)
    assert report["frames"] == rate // 2
    assert report["stats"]["dropped"] == 0 and report["stats"]["lost"] == 0


def test_driver_over_pty_conforms():
    with PtyEmulator(FSR16Emulator(RampSource())) as pty:
        mat = FSR16Mat(pty.path, FSR16Config(rate_hz=100), clock=WallClock())
        report = check_pressure_mat(mat, time.sleep)
        assert pty.error is None
    assert 25 <= report["frames"] <= 75
    assert report["stats"]["dropped"] == 0


def test_driver_over_pty_survives_the_port_vanishing():
    pty = PtyEmulator(FSR16Emulator(RampSource()))
    mat = FSR16Mat(pty.path, FSR16Config(reconnect_backoff_ms=20, reconnect_backoff_max_ms=40), clock=WallClock())
    mat.connect()
    got = 0
    deadline = time.monotonic() + 2.0
    while got < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
        got += len(mat.read())
    assert got >= 5
    pty.close()  # the USB cable is pulled
    for _ in range(30):
        time.sleep(0.01)
        assert mat.read() == []  # never raises
    kinds = [e.kind for e in mat.events()]
    assert kinds == ["mat.port_lost"]
    assert mat.stats()["reconnect_attempts"] >= 2  # the device path is gone: retries fail, backing off
    mat.disconnect()
    mat.disconnect()


# --- the checker can fail --------------------------------------------------------------------


class _Broken(PressureMat):
    """A mattress that breaks one rule, picked by ``fault``."""

    def __init__(self, clock: SimClock, fault: str) -> None:
        super().__init__()
        self.clock, self.fault = clock, fault
        self.inner = SimPressureMat(RampSource(), clock)
        self.last: list[PressureFrame] = []

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        if self.fault == "disconnect_twice_raises" and not self.inner._connected:
            raise RuntimeError("already disconnected")
        self.inner.disconnect()

    def read(self) -> list[PressureFrame]:
        frames = self.inner.read()
        if self.fault == "float_counts":
            frames = [PressureFrame(f.t_s, f.seq, f.counts.astype(float), f.board_time_us) for f in frames]
        if self.fault == "repeats":
            frames, self.last = self.last + frames, frames
        if self.fault == "newest_first":
            frames = frames[::-1]
        if self.fault == "too_big":
            frames = [PressureFrame(f.t_s, f.seq, np.full(16, 5000, np.uint16), f.board_time_us) for f in frames]
        if self.fault == "slow_clock_time":
            frames = [PressureFrame(f.t_s * 2, f.seq, f.counts, f.board_time_us) for f in frames]
        return frames

    def stats(self) -> dict[str, int]:
        n = self.inner.stats()["frames_ok"]
        return {"frames_ok": -n} if self.fault == "shrinking_stats" else {"frames_ok": n}


@pytest.mark.parametrize(
    "fault, message",
    [
        ("float_counts", "uint16"),
        ("repeats", "oldest first|already returned"),
        ("newest_first", "oldest first"),
        ("too_big", "12-bit"),
        ("slow_clock_time", "board time spans"),
        ("shrinking_stats", "counters only grow"),
        ("disconnect_twice_raises", "already disconnected"),
    ],
)
def test_checker_catches_broken_mattresses(fault, message):
    clock = SimClock()
    with pytest.raises((ConformanceError, RuntimeError), match=message):
        check_pressure_mat(_Broken(clock, fault), clock.advance)


def test_checker_catches_no_frames():
    clock = SimClock()
    mat = SimPressureMat(RampSource(), clock)
    with pytest.raises(ConformanceError, match="0 frames"):
        check_pressure_mat(mat, lambda dt: None)
