"""firmware/fsr16/main.py on the host: mux select order, settling, scaling, frames, timer, errors,
and the host driver talking to the firmware logic (firmware in the loop)."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices import boards_codec as bc
from pacavatar.devices.pressure_mat.check import check_pressure_mat
from pacavatar.devices.pressure_mat.fsr16 import FSR16Mat
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator
from pacavatar.devices.transport import MemoryPort


@pytest.fixture
def rig(firmware, fake_time, fake_mux):
    fw, machine = firmware("fsr16")
    out = bytearray()
    board = fw.build(out.extend)
    levels = np.arange(16) * 273  # 0, 273, ... 4095
    mux = fake_mux(board.select, levels, fake_time, fw.SETTLE_US)
    board.adc.mux = mux
    return fw, machine, board, mux, out


def frames(out: bytearray) -> list[bc.Frame]:
    got = bc.StreamDecoder().feed(bytes(out))
    out.clear()
    return got


def test_wiring(rig):
    fw, machine, board, mux, out = rig
    assert [p.id for p in board.select] == [2, 3, 4, 5]
    assert all(p.mode == machine.Pin.OUT for p in board.select)
    assert board.adc.pin == 26


def test_mux_select_order_settling_and_scaling(rig, fake_time):
    fw, machine, board, mux, out = rig
    counts = [board.read_channel(ch) for ch in range(16)]
    assert mux.order == list(range(16))
    assert mux.unsettled == []
    assert counts == list(mux.levels)  # 12-bit counts back from read_u16's 16-bit scale
    assert fake_time.sleeps == [fw.SETTLE_US] * 16
    # S0 is the least significant select bit: channel 5 = S0 high, S1 low, S2 high, S3 low
    board.read_channel(5)
    assert [p.value() for p in board.select] == [1, 0, 1, 0]


@pytest.mark.parametrize("raw12", [0, 1, 255, 256, 2048, 4094, 4095])
def test_scaling_is_exact(rig, raw12):
    fw, machine, board, mux, out = rig
    mux.levels = [raw12] * 16
    assert board.read_channel(3) == raw12


def test_info_is_the_emulators(rig):
    fw, machine, board, mux, out = rig
    board.feed(bc.encode_frame(bc.GetInfo(0)))
    (info,) = frames(out)
    emu = FSR16Emulator(source=None)
    assert info.text.encode() == bc.Info.of(0, emu.info_fields()).payload()


def test_start_arms_the_timer_and_samples_are_byte_identical(rig, fake_time):
    fw, machine, board, mux, out = rig
    board.feed(bc.encode_frame(bc.SetRate(0, 50)) + bc.encode_frame(bc.Start(1)))
    assert out == bytearray(bc.encode_frame(bc.Ack(0, 0)) + bc.encode_frame(bc.Ack(1, 1)))
    out.clear()
    assert board.timer.freq == 50 and board.timer.mode == machine.Timer.PERIODIC
    fake_time.advance_us(20_000)
    board.timer.fire()
    board.service()
    # board time is taken when sampling starts (before the 16 settling delays): 20 ms after boot
    levels = np.array(mux.levels, dtype=np.uint16)
    assert bytes(out) == bc.encode_frame(bc.Sample(2, 20_000, levels))


def test_no_samples_before_start_or_after_stop(rig, fake_time):
    fw, machine, board, mux, out = rig
    board.on_timer(None)
    board.service()
    assert out == bytearray()
    board.feed(bc.encode_frame(bc.Start(0)))
    board.timer.fire()
    board.timer.fire()
    board.service()
    assert [type(f) for f in frames(out)] == [bc.Ack, bc.Sample, bc.Sample]
    board.feed(bc.encode_frame(bc.Stop(1)))
    assert board.timer.callback is None
    board.on_timer(None)
    board.service()
    assert [type(f) for f in frames(out)] == [bc.Ack]


def test_set_rate_while_streaming_rearms(rig):
    fw, machine, board, mux, out = rig
    board.feed(bc.encode_frame(bc.Start(0)) + bc.encode_frame(bc.SetRate(1, 200)))
    assert board.timer.inits == [100, 200]


@pytest.mark.parametrize("rate", [0, 9, 201, 255])
def test_rate_out_of_range_is_error_4(rig, rate):
    fw, machine, board, mux, out = rig
    board.feed(bc.encode_frame(bc.SetRate(7, rate)))
    assert frames(out) == [bc.ErrorFrame(0, 4, 7)]
    assert board.rate_hz == 100


def test_error_codes(rig):
    fw, machine, board, mux, out = rig
    wire = bytearray(bc.encode_frame(bc.Start(3)))
    wire[3] ^= 0x01  # a CRC byte: the seq byte is intact
    board.feed(bytes(wire) + bc.encode_raw(0x04, 4, b"\x00") + bc.encode_frame(bc.SetVibration(5, (0,) * 8, 1)))
    assert [(f.code, f.offending_seq) for f in frames(out)] == [(1, 3), (2, 4), (3, 5)]


def test_board_time_is_u32_across_the_ticks_wrap(rig, fake_time):
    fw, machine, board, mux, out = rig
    board.board_us = 2**32 - 15_000  # close to the u32 wrap
    fake_time.us = 2**30 - 5_000  # and the ticks_us wrap
    board._last_ticks = fake_time.ticks_us()
    board.feed(bc.encode_frame(bc.Start(0)))
    times = []
    for _ in range(4):
        fake_time.advance_us(10_000)
        board.timer.fire()
        board.service()
        times += [f.board_time_us for f in frames(out) if isinstance(f, bc.Sample)]
    steps = np.diff(np.array(times, dtype=np.int64)) % 2**32
    assert times[0] > 2**32 - 15_000 and times[-1] < 30_000
    assert all(9_000 < s < 11_000 for s in steps)


class FirmwareInTheLoop:
    """The firmware logic as an Emulator (transport.py): timer periods fired on the MemoryPort clock."""

    def __init__(self, board, fake_time, levels_at) -> None:
        self.board, self.clock, self.levels_at = board, fake_time, levels_at
        self.out = bytearray()
        board.link.write = self.out.extend
        self._inits = 0
        self._next_us = 0

    def _run_to(self, t_s: float) -> None:
        target = round(t_s * 1e6)
        timer = self.board.timer
        while timer.callback is not None and self._next_us <= target:
            self.clock.us = max(self.clock.us, self._next_us)
            self.board.adc.mux.levels = self.levels_at(self._next_us * 1e-6)
            timer.fire()
            self.board.service()
            self._next_us += round(1e6 / timer.freq)
        self.clock.us = max(self.clock.us, target)
        self.board.service()

    def receive(self, data: bytes, t_s: float) -> None:
        self._run_to(t_s)
        self.board.feed(data)
        if len(self.board.timer.inits) != self._inits:  # (re)armed: the next period starts now
            self._inits = len(self.board.timer.inits)
            self._next_us = self.clock.us + round(1e6 / self.board.timer.freq)

    def poll(self, t_s: float) -> bytes:
        self._run_to(t_s)
        out = bytes(self.out)
        self.out.clear()
        return out


def test_host_driver_conforms_against_the_firmware(rig, fake_time):
    fw, machine, board, mux, out = rig
    clock = SimClock()
    loop = FirmwareInTheLoop(board, fake_time, lambda t: (np.arange(16) * 250 + round(t * 1000)) % 4096)
    mat = FSR16Mat(MemoryPort(loop, clock.now), clock=clock)
    report = check_pressure_mat(mat, clock.advance)
    assert report["frames"] == 50
    assert report["stats"]["dropped"] == 0 and report["stats"]["lost"] == 0
    assert mux.unsettled == []


class _Poller:
    def __init__(self, data: bytes) -> None:
        self.data = bytearray(data)

    def poll(self, timeout_ms: int):
        return [(0, 1)] if self.data else []


class _Stdin:
    def __init__(self, poller: _Poller) -> None:
        self.p = poller

    def read(self, n: int) -> bytes:
        out = bytes(self.p.data[:n])
        del self.p.data[:n]
        return out


def test_main_loop_reads_commands_byte_by_byte_and_samples(rig, fake_time):
    fw, machine, board, mux, out = rig
    poller = _Poller(bc.encode_frame(bc.GetInfo(0)) + bc.encode_frame(bc.Start(1)))
    fw.serve(board, poller, _Stdin(poller), iterations=100)
    board.timer.fire()
    fw.serve(board, poller, _Stdin(poller), iterations=1)
    assert [type(f) for f in frames(out)] == [bc.Info, bc.Ack, bc.Sample]
