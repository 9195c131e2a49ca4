"""check_belt on the simulated belt and on the VIB8 driver against its emulator, over MemoryPort
and over a pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pacavatar.clock import SimClock, WallClock
from pacavatar.devices.belt.base import Belt, NullBelt
from pacavatar.devices.belt.check import ConformanceError, check_belt
from pacavatar.devices.belt.sim import SimBelt
from pacavatar.devices.belt.vib8 import VIB8Belt
from pacavatar.devices.belt.vib8_emulator import VIB8Emulator
from pacavatar.devices.transport import MemoryPort, PtyEmulator
from pacavatar.msgs import BeltPattern


def test_sim_belt_conforms():
    clock = SimClock()
    belt = SimBelt(clock)
    check_belt(belt, clock.advance, motors=lambda: belt.intensities(clock.now()))


def test_driver_over_memory_port_conforms():
    clock = SimClock()
    emu = VIB8Emulator()
    belt = VIB8Belt(MemoryPort(emu, clock.now), clock=clock)
    report = check_belt(belt, clock.advance, motors=lambda: emu.intensities(clock.now()))
    assert report["stats"]["acks_missing"] == 0 and report["stats"]["dropped"] == 0


def test_driver_over_pty_conforms():
    emu = VIB8Emulator()
    with PtyEmulator(emu) as pty:
        belt = VIB8Belt(pty.path, clock=WallClock())
        report = check_belt(belt, time.sleep, motors=lambda: emu.intensities(time.monotonic()))
        assert pty.error is None
    assert report["stats"]["dropped"] == 0


class _Unclipped(SimBelt):
    def send(self, pattern: BeltPattern) -> BeltPattern:
        super().send(pattern)
        return pattern


class _NoTtl(SimBelt):
    def intensities(self, t_s: float) -> np.ndarray:
        return self._levels.copy()


class _Blocking(SimBelt):
    def send(self, pattern: BeltPattern) -> BeltPattern:
        time.sleep(0.06)
        return super().send(pattern)


@pytest.mark.parametrize(
    "cls, message",
    [(_Unclipped, "uint8|clip"), (_NoTtl, "after the ttl ran out"), (_Blocking, "must not wait")],
)
def test_checker_catches_broken_belts(cls, message):
    clock = SimClock()
    belt = cls(clock)
    with pytest.raises(ConformanceError, match=message):
        check_belt(belt, clock.advance, motors=lambda: belt.intensities(clock.now()))


def test_null_belt_is_caught_not_clipping():
    with pytest.raises(ConformanceError):
        check_belt(NullBelt(), lambda dt: None)


def test_not_a_belt():
    with pytest.raises(ConformanceError, match="not a Belt"):
        check_belt(object(), lambda dt: None)  # type: ignore[arg-type]
    assert issubclass(SimBelt, Belt)
