"""FSR16Mat against the FSR16 emulator over MemoryPort: handshake, frames, time, counters, reconnect."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from _fakes import RampSource, ramp_counts
from pacavatar.clock import SimClock
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.boards_codec import GetInfo, SetRate, Start, Stop
from pacavatar.devices.pressure_mat.fsr16 import FSR16Config, FSR16Mat
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator
from pacavatar.devices.transport import MemoryPort
from pacavatar.msgs import PressureFrame

FAST = FSR16Config(answer_timeout_ms=20, answer_retries=0)


def make(config: FSR16Config = FSR16Config(), board_time0_us: int = 0, t0_s: float = 0.0):
    clock = SimClock(t0_s)
    emu = FSR16Emulator(RampSource(), board_time0_us=board_time0_us)
    port = MemoryPort(emu, clock.now)
    return clock, emu, port, FSR16Mat(port, config, clock=clock)


def read_ticks(clock: SimClock, mat: FSR16Mat, n: int) -> list[PressureFrame]:
    """``n`` reads of the mattress, 10 ms of simulated time apart: the frames they return."""
    frames: list[PressureFrame] = []
    for _ in range(n):
        clock.advance(0.01)
        frames += mat.read()
    return frames


def test_constructor_does_not_touch_the_port():
    clock, emu, port, mat = make()
    assert port.bytes_to_device == 0 and emu.received == []


def test_connect_handshake_in_order():
    clock, emu, port, mat = make(FSR16Config(rate_hz=50))
    mat.connect()
    assert emu.received == [GetInfo(0), SetRate(1, 50), Start(2)]
    assert emu.streaming and emu.rate_hz == 50
    assert mat.identity() == {
        "board": "fsr16",
        "fw": "1.0.0",
        "channels": 16,
        "adc_bits": 12,
        "rate_hz": 100,
        "port": "MemoryPort",
    }


def test_frames_carry_counts_and_sample_times():
    clock, emu, port, mat = make(t0_s=5.0)
    mat.connect()
    frames = read_ticks(clock, mat, 50)
    assert len(frames) == 50
    assert [f.seq for f in frames] == list(range(50))
    # in lockstep each frame is read when it is taken: t_s is the exact sample time
    assert [f.t_s for f in frames] == pytest.approx([5.0 + 0.01 * (k + 1) for k in range(50)], abs=1e-9)
    for f in frames:
        np.testing.assert_array_equal(f.counts, ramp_counts(f.t_s))
        assert f.counts.dtype == np.uint16


def test_late_reads_still_time_frames_by_board_clock():
    clock, emu, port, mat = make()
    mat.connect()
    clock.advance(0.01)
    mat.read()  # one frame read on time fixes the offset
    clock.advance(0.25)  # then the host is late
    frames = mat.read()
    assert len(frames) == 25
    assert frames[0].t_s == pytest.approx(0.02) and frames[-1].t_s == pytest.approx(0.26)
    assert all(f.t_s <= clock.now() for f in frames)


def test_board_time_wrap_is_unwrapped():
    clock, emu, port, mat = make(board_time0_us=2**32 - 30_000)
    mat.connect()
    frames = read_ticks(clock, mat, 6)
    times = [f.board_time_us for f in frames]
    assert np.all(np.diff(times) == 10_000)
    assert times[-1] > 2**32
    assert np.all(np.diff([f.t_s for f in frames]) == pytest.approx(0.01))


def test_seq_wrap_and_lost_frames_counted():
    clock, emu, port, mat = make()
    mat.connect()
    frames = []
    for i in range(400):  # seq wraps more than once
        if i == 300:
            emu.faults.skip_samples = 5
        clock.advance(0.01)
        frames += mat.read()
    assert len(frames) == 395
    seqs = [f.seq for f in frames]
    assert seqs == sorted(seqs) and seqs[-1] == 399  # unwrapped, gap included
    assert mat.stats()["lost"] == 5


def test_corruption_is_dropped_and_counted_never_raised():
    clock, emu, port, mat = make()
    mat.connect()
    got = 0
    for i in range(100):
        if i % 10 == 0:
            emu.faults.corrupt_frames = 1
        if i == 55:
            emu.inject(b"\x00\x01\x02\x03noise\xff\xfe")
        clock.advance(0.01)
        got += len(mat.read())
    s = mat.stats()
    # 10 corrupted frames, and the frame right after the noise (no 0x00 ends the noise)
    assert got == 89
    assert s["dropped"] >= 11 and s["lost"] == 11
    assert s["dropped_crc"] + s["dropped_cobs"] + s["dropped_short"] >= 11


@pytest.mark.parametrize("rate", [9, 201])
def test_config_rate_validated(rate):
    with pytest.raises(ValueError, match="rate_hz"):
        FSR16Config(rate_hz=rate)


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        FSR16Config().rate_hz = 50  # type: ignore[misc]


def test_silent_board_times_out_naming_the_mattress():
    clock, emu, port, mat = make(FAST)
    emu.faults.mute = True
    with pytest.raises(DeviceTimeout, match="mattress .*GET_INFO"):
        mat.connect()
    assert mat.read() == []


def test_wrong_board_is_refused():
    clock, emu, port, mat = make(FAST)
    emu.faults.info_override = {"board": "vib8", "fw": "1.0.0"}
    with pytest.raises(DeviceError, match="mattress .*expected board 'fsr16'.*'vib8'"):
        mat.connect()


def test_invalid_info_is_refused():
    clock, emu, port, mat = make(FAST)
    emu.faults.info_override = ["not", "an", "object"]  # type: ignore[assignment]
    with pytest.raises(DeviceError, match="mattress .*invalid INFO"):
        mat.connect()


def test_error_answer_to_set_rate_is_a_device_error():
    class RefuseRate(FSR16Emulator):
        def act(self, frame, t_s):
            if isinstance(frame, SetRate):
                return 4
            return super().act(frame, t_s)

    clock = SimClock()
    mat = FSR16Mat(MemoryPort(RefuseRate(RampSource()), clock.now), FAST, clock=clock)
    with pytest.raises(DeviceError, match=r"mattress .*refused SET_RATE 100 Hz: ERROR 4 \(out_of_range\)"):
        mat.connect()


def test_lost_answer_is_retried():
    clock, emu, port, mat = make(FSR16Config(answer_timeout_ms=20, answer_retries=1))
    emu.faults.drop_answers = 1  # the first INFO never arrives
    mat.connect()
    assert [type(f) for f in emu.received] == [GetInfo, GetInfo, SetRate, Start]


def test_disconnect_stops_and_is_idempotent():
    clock, emu, port, mat = make()
    mat.connect()
    clock.advance(0.05)
    mat.read()
    mat.disconnect()
    assert isinstance(emu.received[-1], Stop) and not emu.streaming
    n = len(emu.received)
    mat.disconnect()
    assert len(emu.received) == n
    clock.advance(0.1)
    assert mat.read() == []
    assert port.is_open  # a port object given by the caller stays the caller's


def test_stats_only_grow():
    clock, emu, port, mat = make()
    mat.connect()
    prev = mat.stats()
    for i in range(30):
        emu.faults.corrupt_frames = i % 2
        clock.advance(0.01)
        mat.read()
        now = mat.stats()
        assert all(now[k] >= v for k, v in prev.items())
        prev = now


def test_port_vanishing_is_survived_with_backoff_and_reconnect(caplog):
    cfg = FSR16Config(reconnect_backoff_ms=100, reconnect_backoff_max_ms=400)
    clock, emu, port, mat = make(cfg)
    mat.connect()
    frames = read_ticks(clock, mat, 10)
    port.is_open = False  # the cable is pulled: every read and write raises OSError
    attempts = []
    with caplog.at_level(logging.WARNING):
        for _ in range(150):  # 1.5 s without the board
            clock.advance(0.01)
            before = mat.stats()["reconnect_attempts"]
            assert mat.read() == []
            if mat.stats()["reconnect_attempts"] > before:
                attempts.append(round(clock.now(), 2))
    # retries back off: 100, 200, 400, 400 ms... after the loss at 0.11 s
    assert attempts[:4] == pytest.approx([0.21, 0.41, 0.81, 1.21])
    assert [e.kind for e in mat.events()] == ["mat.port_lost"]
    assert "mattress" in caplog.text
    emu.poll(clock.now())  # what the board sent while unplugged never arrived
    port.is_open = True  # plugged back in
    frames += read_ticks(clock, mat, 60)
    assert [e.kind for e in mat.events()] == ["mat.reconnected"]
    s = mat.stats()
    assert s["reconnects"] == 1 and s["port_lost"] == 1
    assert len(frames) > 10 + 30
    # time and seq stay increasing across the reconnect
    assert all(
        b.t_s >= a.t_s and b.seq > a.seq and b.board_time_us > a.board_time_us for a, b in zip(frames, frames[1:])
    )
    assert frames[-1].t_s <= clock.now()


def test_board_going_silent_counts_as_lost_and_comes_back():
    clock, emu, port, mat = make(FSR16Config(silence_timeout_ms=100, reconnect_backoff_ms=50))
    mat.connect()
    read_ticks(clock, mat, 10)
    emu.reboot()  # the board resets: streaming stops until a new START
    read_ticks(clock, mat, 40)
    assert [e.kind for e in mat.events()] == ["mat.port_lost", "mat.reconnected"]
    assert emu.streaming
    assert len(read_ticks(clock, mat, 10)) == 10


def test_lockstep_path_runs_18000_frames():
    clock, emu, port, mat = make()
    mat.connect()
    assert len(read_ticks(clock, mat, 18_000)) == 18_000
    assert mat.stats()["lost"] == 0 and mat.stats()["dropped"] == 0


def test_connect_again_after_a_board_reboot_keeps_time_increasing():
    clock, emu, port, mat = make(board_time0_us=3_000_000_000)
    mat.connect()
    frames = read_ticks(clock, mat, 20)
    mat.disconnect()
    emu.reboot()
    emu.board_time0_us = 0  # the rebooted board's clock starts again near 0
    clock.advance(1.0)
    mat.connect()
    frames += read_ticks(clock, mat, 20)
    assert len(frames) == 40
    assert all(
        b.board_time_us > a.board_time_us and b.seq > a.seq and b.t_s > a.t_s for a, b in zip(frames, frames[1:])
    )
    assert frames[20].t_s == pytest.approx(1.21) and frames[-1].t_s == pytest.approx(clock.now())
    # board time jumps by the host-side gap, not by a u32 wrap
    assert frames[20].board_time_us - frames[19].board_time_us < 2_000_000


class ReopenablePort(MemoryPort):
    """A port object with its own open(), as serial.Serial has: the driver re-opens it after a loss."""

    def __init__(self, emulator, clock) -> None:
        super().__init__(emulator, clock)
        self.opens = 0

    def open(self) -> None:
        self.opens += 1
        self.is_open = True


def test_a_caller_port_with_open_is_reopened_not_closed():
    clock = SimClock()
    emu = FSR16Emulator(RampSource())
    port = ReopenablePort(emu, clock.now)
    mat = FSR16Mat(port, FSR16Config(reconnect_backoff_ms=50), clock=clock)
    mat.connect()
    clock.advance(0.01)
    assert len(mat.read()) == 1
    port.is_open = False  # the port object reports closed (e.g. pyserial after an I/O error)
    read_ticks(clock, mat, 20)
    assert port.opens == 1
    assert [e.kind for e in mat.events()] == ["mat.port_lost", "mat.reconnected"]
    mat.disconnect()
    assert port.is_open  # the caller's port is left open for the caller
