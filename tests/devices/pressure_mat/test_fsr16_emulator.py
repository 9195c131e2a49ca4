"""The FSR16 emulator speaks boards.md: answers, ERROR codes, streaming rate, board-time wrap, faults."""

from __future__ import annotations

import numpy as np
import pytest

from _fakes import RampSource, ramp_counts
from pacavatar.devices import boards_codec as bc
from pacavatar.devices.boards_codec import Ack, ErrorFrame, GetInfo, Info, Sample, SetRate, SetVibration, Start, Stop
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator


def talk(emu: FSR16Emulator, frame: bc.Frame, t_s: float = 0.0) -> list[bc.Frame]:
    emu.receive(bc.encode_frame(frame), t_s)
    dec = bc.StreamDecoder()
    return dec.feed(emu.poll(t_s))


def test_get_info_answers_fsr16_json():
    (info,) = talk(FSR16Emulator(RampSource()), GetInfo(0))
    assert isinstance(info, Info)
    assert info.fields() == {"board": "fsr16", "fw": "1.0.0", "channels": 16, "adc_bits": 12, "rate_hz": 100}


@pytest.mark.parametrize("rate, ok", [(9, False), (10, True), (100, True), (200, True), (201, False), (0, False)])
def test_set_rate_range(rate, ok):
    emu = FSR16Emulator(RampSource())
    (ans,) = talk(emu, SetRate(7, rate))
    if ok:
        assert ans == Ack(0, 7)
        assert emu.rate_hz == rate
    else:
        assert ans == ErrorFrame(0, bc.ErrorCode.OUT_OF_RANGE, 7)
        assert emu.rate_hz == 100


def test_error_codes_for_damaged_host_frames():
    emu = FSR16Emulator(RampSource())
    good = bc.encode_frame(Start(4))
    body = bc.cobs_decode(good[:-1])
    bad_crc = bc.cobs_encode(body[:-1] + bytes([body[-1] ^ 0xFF])) + b"\x00"
    wrong_len = bc.encode_raw(bc.FrameType.STOP, 5, b"\x01")
    unknown = bc.encode_frame(SetVibration(6, (1,) * 8, 100))  # VIB8-only type
    emu.receive(bad_crc + wrong_len + unknown, 0.0)
    answers = bc.StreamDecoder().feed(emu.poll(0.0))
    assert [(a.code, a.offending_seq) for a in answers] == [(1, 4), (2, 5), (3, 6)]
    assert not emu.streaming


def test_streams_at_the_set_rate_after_start_until_stop():
    emu = FSR16Emulator(RampSource())
    dec = bc.StreamDecoder()
    emu.receive(bc.encode_frame(SetRate(0, 200)) + bc.encode_frame(Start(1)), 1.0)
    assert [type(f) for f in dec.feed(emu.poll(1.0))] == [Ack, Ack]
    frames = dec.feed(emu.poll(2.0))
    assert len(frames) == 200 and all(isinstance(f, Sample) for f in frames)
    times = np.array([f.board_time_us for f in frames])
    np.testing.assert_array_equal(np.diff(times), 5000)
    assert times[0] == 1_005_000
    np.testing.assert_array_equal(frames[0].counts, ramp_counts(1.005))
    emu.receive(bc.encode_frame(Stop(2)), 2.0)
    assert [type(f) for f in dec.feed(emu.poll(3.0))] == [Ack]
    assert dec.lost == 0


def test_samples_due_before_a_command_are_sent_before_its_answer():
    emu = FSR16Emulator(RampSource())
    dec = bc.StreamDecoder()
    emu.receive(bc.encode_frame(Start(0)), 0.0)
    emu.receive(bc.encode_frame(Stop(1)), 0.05)  # no poll in between
    frames = dec.feed(emu.poll(0.1))
    assert [type(f).__name__ for f in frames] == ["Ack"] + ["Sample"] * 5 + ["Ack"]


def test_board_time_wraps_u32():
    emu = FSR16Emulator(RampSource(), board_time0_us=2**32 - 25_000)
    dec = bc.StreamDecoder()
    emu.receive(bc.encode_frame(Start(0)), 0.0)
    frames = [f for f in dec.feed(emu.poll(0.05)) if isinstance(f, Sample)]
    assert [f.board_time_us for f in frames] == [2**32 - 15_000, 2**32 - 5_000, 5_000, 15_000, 25_000]


def test_counts_saturate_at_4095():
    class Big:
        def counts(self, t_s):
            return np.full(16, 70000, dtype=np.int64)

    emu = FSR16Emulator(Big())
    emu.receive(bc.encode_frame(Start(0)), 0.0)
    frames = [f for f in bc.StreamDecoder().feed(emu.poll(0.01)) if isinstance(f, Sample)]
    assert frames[0].counts.tolist() == [4095] * 16


def test_fault_hooks():
    emu = FSR16Emulator(RampSource())
    dec = bc.StreamDecoder()
    emu.receive(bc.encode_frame(Start(0)), 0.0)
    emu.faults.skip_samples = 3
    emu.faults.corrupt_frames = 1
    frames = dec.feed(emu.poll(0.1))
    assert sum(isinstance(f, Sample) for f in frames) == 10 - 3 - 1
    assert dec.lost == 4 and dec.dropped_total == 1
    emu.faults.mute = True
    assert emu.poll(0.5) == b""
    emu.faults.mute = False
    emu.faults.info_override = {"board": "vib8"}
    emu.faults.error_next = [2]
    emu.receive(bc.encode_frame(GetInfo(1)) + bc.encode_frame(GetInfo(2)), 0.5)
    tail = [f for f in dec.feed(emu.poll(0.5)) if not isinstance(f, Sample)]
    assert tail[0] == ErrorFrame(tail[0].seq, 2, 1)
    assert tail[1].fields() == {"board": "vib8"}
    emu.inject(b"\x05garbage\x00")
    dec.feed(emu.poll(0.5))
    assert dec.dropped_total == 2


def test_reboot_stops_streaming_and_restarts_seq():
    emu = FSR16Emulator(RampSource())
    emu.receive(bc.encode_frame(SetRate(0, 50)) + bc.encode_frame(Start(1)), 0.0)
    emu.poll(0.1)
    emu.reboot()
    assert not emu.streaming and emu.rate_hz == 100
    (info,) = talk(emu, GetInfo(2), 0.2)
    assert info.seq == 0


def test_sample_payload_fast_path_gives_the_bytes_of_the_adc_path():
    """The uint16 fast path (the array's own bytes) against ``adc_counts`` + struct, on counts that
    are in range, at the 4095 edge, above it (the high-byte test must send them to the clip), and
    sources that are not 16 little-endian uint16 (other dtypes, byte order, strided views)."""
    import struct

    from pacavatar.devices.pressure_mat.fsr16_emulator import adc_counts, sample_payload

    def reference(t_us, values):
        return struct.pack("<I16H", t_us, *adc_counts(values))

    rng = np.random.default_rng(13)
    cases = [rng.integers(0, 4096, 16).astype(np.uint16) for _ in range(200)]
    cases += [np.full(16, 4095, np.uint16), np.zeros(16, np.uint16), np.arange(16, dtype=np.uint16) * 273]
    for hi in (4096, 4351, 65535):  # 0x1000: high byte 0x10, the first that must saturate
        a = rng.integers(0, 4096, 16).astype(np.uint16)
        a[rng.integers(0, 16)] = hi
        cases.append(a)
    cases += [
        rng.integers(-100, 70000, 16),  # int64, negative and too big
        rng.uniform(0, 4095, 16),  # floats are truncated by astype, as the ADC path does
        rng.integers(0, 4096, 16).astype(">u2"),  # big-endian: its bytes are not the wire's
        rng.integers(0, 4096, 32).astype(np.uint16)[::2],  # a strided view
        rng.integers(0, 4096, 16).astype(np.uint16).tolist(),  # a plain list
    ]
    for k, values in enumerate(cases):
        t_us = int(rng.integers(0, 2**32))
        assert sample_payload(t_us, values) == reference(t_us, values), k
    with pytest.raises(ValueError):
        sample_payload(0, np.zeros(15, np.uint16))
