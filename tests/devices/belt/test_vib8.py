"""VIB8Belt against the VIB8 emulator over MemoryPort: handshake, send, async ACKs, reconnect."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.belt.vib8 import VIB8Belt, VIB8Config
from pacavatar.devices.belt.vib8_emulator import VIB8Emulator
from pacavatar.devices.boards_codec import GetInfo, SetVibration, Start, Stop
from pacavatar.devices.transport import MemoryPort
from pacavatar.msgs import BeltPattern

FAST = VIB8Config(answer_timeout_ms=20, answer_retries=0)


def make(config: VIB8Config = VIB8Config(), emu: VIB8Emulator | None = None):
    clock = SimClock()
    emu = emu or VIB8Emulator()
    port = MemoryPort(emu, clock.now)
    return clock, emu, port, VIB8Belt(port, config, clock=clock)


def test_constructor_does_not_touch_the_port():
    clock, emu, port, belt = make()
    assert port.bytes_to_device == 0


def test_connect_checks_identity():
    clock, emu, port, belt = make()
    belt.connect()
    assert emu.received == [GetInfo(0)]
    assert belt.identity()["board"] == "vib8"


def test_wrong_board_and_silence_are_refused():
    clock, emu, port, belt = make(FAST)
    emu.faults.info_override = {"board": "fsr16"}
    with pytest.raises(DeviceError, match="belt .*expected board 'vib8'"):
        belt.connect()
    clock, emu, port, belt = make(FAST)
    emu.faults.mute = True
    with pytest.raises(DeviceTimeout, match="belt .*did not answer GET_INFO"):
        belt.connect()


def test_send_clips_and_drives_the_motors():
    clock, emu, port, belt = make()
    belt.connect()
    sent = belt.send(BeltPattern(0.0, np.array([-5, 0, 10, 100, 255, 256, 999, 7]), ttl_ms=0))
    assert sent.intensities.tolist() == [0, 0, 10, 100, 255, 255, 255, 7] and sent.ttl_ms == 1
    assert emu.received[-1] == SetVibration(1, (0, 0, 10, 100, 255, 255, 255, 7), 1)
    belt.send(BeltPattern(0.0, np.full(8, 50), ttl_ms=250))
    clock.advance(0.2)
    assert emu.intensities(clock.now()).tolist() == [50] * 8
    clock.advance(0.06)
    assert not emu.intensities(clock.now()).any()  # the board's own time-to-live stop
    assert belt.stats()["acks"] == 2 and belt.stats()["acks_missing"] == 0


def test_missing_acks_and_errors_are_counted_without_blocking():
    clock, emu, port, belt = make(VIB8Config(ack_timeout_ms=50))
    belt.connect()
    emu.faults.drop_answers = 3
    for _ in range(6):
        belt.send(BeltPattern(0.0, np.full(8, 9), ttl_ms=250))
        clock.advance(0.1)
    s = belt.stats()
    assert s["sent"] == 6 and s["acks"] == 3 and s["acks_missing"] == 3
    assert [e.kind for e in belt.events()] == ["belt.ack_missing"]
    emu.faults.error_next = [4]
    belt.send(BeltPattern(0.0, np.full(8, 9), ttl_ms=250))
    assert belt.stats()["board_errors"] == 1
    (ev,) = belt.events()
    assert ev.kind == "belt.board_error" and ev.data["code"] == 4


def test_ping_and_disconnect():
    clock, emu, port, belt = make(FAST)
    assert belt.ping() is False  # not connected
    belt.connect()
    assert belt.ping() is True
    assert isinstance(emu.received[-1], Start)
    emu.faults.mute = True
    assert belt.ping() is False
    emu.faults.mute = False
    belt.send(BeltPattern(0.0, np.full(8, 200), ttl_ms=5000))
    belt.disconnect()
    assert emu.received[-2] == SetVibration(emu.received[-2].seq, (0,) * 8, 1)
    assert isinstance(emu.received[-1], Stop)
    assert not emu.intensities(clock.now()).any()
    n = len(emu.received)
    belt.disconnect()
    belt.send(BeltPattern(0.0, np.full(8, 200), ttl_ms=5000))
    assert len(emu.received) == n
    assert belt.stats()["unsent"] == 1


def test_port_vanishing_is_survived():
    clock, emu, port, belt = make(VIB8Config(reconnect_backoff_ms=100, reconnect_backoff_max_ms=200))
    belt.connect()
    p = BeltPattern(0.0, np.full(8, 30), ttl_ms=250)
    belt.send(p)
    port.is_open = False  # unplugged
    for _ in range(10):  # 10 Hz for 1 s: send() never raises
        clock.advance(0.1)
        assert belt.send(p).intensities.tolist() == [30] * 8
    assert not emu.intensities(clock.now()).any()  # the board stopped by itself
    assert [e.kind for e in belt.events()] == ["belt.port_lost"]
    s = belt.stats()
    assert s["unsent"] == 10 and s["port_lost"] == 1 and 3 <= s["reconnect_attempts"] <= 6
    port.is_open = True
    for _ in range(5):
        clock.advance(0.1)
        belt.send(p)
    assert [e.kind for e in belt.events()] == ["belt.reconnected"]
    assert emu.intensities(clock.now()).tolist() == [30] * 8
    assert belt.stats()["reconnects"] == 1


def test_silent_board_is_treated_as_lost():
    clock, emu, port, belt = make(VIB8Config(ack_timeout_ms=50, silence_timeout_ms=300, reconnect_backoff_ms=100))
    belt.connect()
    p = BeltPattern(0.0, np.full(8, 30), ttl_ms=250)
    emu.faults.mute = True
    for _ in range(6):
        clock.advance(0.1)
        belt.send(p)
    assert "belt.port_lost" in [e.kind for e in belt.events()]
    emu.faults.mute = False
    for _ in range(6):
        clock.advance(0.1)
        belt.send(p)
    assert [e.kind for e in belt.events()] == ["belt.reconnected"]


def test_config_validation():
    with pytest.raises(ValueError):
        VIB8Config(ack_timeout_ms=0)
    with pytest.raises(AttributeError):
        VIB8Config().ack_timeout_ms = 5  # type: ignore[misc]
