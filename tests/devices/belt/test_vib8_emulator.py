"""The VIB8 emulator: motor state, time-to-live stop (0 means 500 ms), ERROR codes, faults."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.devices import boards_codec as bc
from pacavatar.devices.belt.vib8_emulator import VIB8Emulator
from pacavatar.devices.boards_codec import Ack, ErrorFrame, GetInfo, SetRate, SetVibration, Start, Stop


def talk(emu: VIB8Emulator, data: bytes, t_s: float) -> list[bc.Frame]:
    emu.receive(data, t_s)
    return bc.StreamDecoder().feed(emu.poll(t_s))


def test_info():
    (info,) = talk(VIB8Emulator(), bc.encode_frame(GetInfo(0)), 0.0)
    assert info.fields() == {"board": "vib8", "fw": "1.0.0", "channels": 8}


def test_pattern_holds_for_its_ttl_then_all_off():
    emu = VIB8Emulator()
    levels = (0, 10, 20, 30, 40, 50, 60, 255)
    (ack,) = talk(emu, bc.encode_frame(SetVibration(3, levels, 250)), 1.0)
    assert ack == Ack(0, 3)
    assert emu.intensities(1.0).tolist() == list(levels)
    assert emu.intensities(1.249).tolist() == list(levels)
    assert not emu.intensities(1.25).any()
    assert emu.intensities(1.1).dtype == np.uint8


def test_ttl_zero_means_500_ms():
    emu = VIB8Emulator()
    talk(emu, bc.encode_frame(SetVibration(0, (9,) * 8, 0)), 0.0)
    assert emu.intensities(0.499).tolist() == [9] * 8
    assert not emu.intensities(0.5).any()
    assert emu.history == [(0.0, (9,) * 8, 500)]


def test_newer_pattern_extends_and_stop_switches_off():
    emu = VIB8Emulator()
    talk(emu, bc.encode_frame(SetVibration(0, (1,) * 8, 100)), 0.0)
    talk(emu, bc.encode_frame(SetVibration(1, (2,) * 8, 100)), 0.08)
    assert emu.intensities(0.15).tolist() == [2] * 8
    (ack,) = talk(emu, bc.encode_frame(Stop(2)), 0.16)
    assert isinstance(ack, Ack) and not emu.intensities(0.16).any()


def test_error_codes():
    emu = VIB8Emulator(max_ttl_ms=1000)
    wire = bc.encode_frame(Start(1))
    bad_crc = bytearray(wire)
    bad_crc[3] ^= 0x10
    answers = talk(
        emu,
        bytes(bad_crc)
        + bc.encode_raw(bc.FrameType.SET_VIBRATION, 2, bytes(9))  # 9 bytes instead of 10
        + bc.encode_frame(SetRate(3, 100))  # FSR16-only: unknown to the belt
        + bc.encode_frame(SetVibration(4, (5,) * 8, 2000)),  # above this board's max ttl
        0.0,
    )
    assert all(isinstance(a, ErrorFrame) for a in answers)
    assert [a.code for a in answers] == [1, 2, 3, 4]
    assert [a.offending_seq for a in answers[1:]] == [2, 3, 4]
    assert not emu.intensities(0.0).any()


def test_faults_drop_and_mute():
    emu = VIB8Emulator()
    emu.faults.drop_answers = 1
    assert talk(emu, bc.encode_frame(SetVibration(0, (1,) * 8, 100)), 0.0) == []
    assert emu.intensities(0.0).tolist() == [1] * 8  # acted on, answer lost
    emu.faults.mute = True
    assert talk(emu, bc.encode_frame(SetVibration(1, (7,) * 8, 100)), 0.01) == []
    assert emu.intensities(0.01).tolist() == [1] * 8  # never reached the board


@pytest.mark.parametrize("ttl", [1, 65535])
def test_ttl_extremes(ttl):
    emu = VIB8Emulator()
    talk(emu, bc.encode_frame(SetVibration(0, (3,) * 8, ttl)), 0.0)
    assert emu.intensities(ttl / 1000 - 1e-4).any()
    assert not emu.intensities(ttl / 1000).any()
