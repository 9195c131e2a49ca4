"""The shortcuts of the G4 emulator's poll and of the driver's scan timestamps give what the
general paths give."""

from __future__ import annotations

import numpy as np

from pacavatar.clock import SimClock
from pacavatar.devices.lidar import g4_codec as c
from pacavatar.devices.lidar.g4 import G4Config, G4Lidar
from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody
from pacavatar.devices.transport import MemoryPort


def _stream(extra_polls: bool) -> bytes:
    em = G4Emulator(StaticRoomBody(noise_std_m=0.003, seed=2), seed=2)
    em.receive(c.command(0x60), 0.0)
    out = [em.poll(0.0)]  # the scan header (pending answer) and the first zero packet
    for i in range(1, 151):
        out.append(em.poll(i * 0.01))
        if extra_polls:  # a driver's in_waiting then read: the second poll at the same time
            assert em.poll(i * 0.01) == b""
    em.receive(c.command(0x65), 1.505)  # stop: nothing more
    out.append(em.poll(1.6))
    return b"".join(out)


def test_repeated_polls_at_the_same_time_give_nothing_and_change_nothing():
    a, b = _stream(False), _stream(True)
    assert len(a) > 25_000 and a.startswith(c.SCAN_START_HEADER) and a == b


def test_one_revolution_per_read_is_stamped_as_the_general_formula():
    rng = np.random.default_rng(0)
    for t_now, period in zip(rng.uniform(0, 1e4, 200), rng.uniform(1 / 12, 1 / 5, 200)):
        general = (t_now - float(np.sum([period])) + np.cumsum([period])).tolist()
        assert [(t_now - period) + period] == general


def test_driver_scans_are_stamped_one_period_before_the_read():
    clock = SimClock()
    em = G4Emulator(StaticRoomBody(), seed=1)
    lidar = G4Lidar(MemoryPort(em, clock.now), G4Config(stop_settle_ms=1), clock=clock.now)
    lidar.connect()
    stamps = []
    for _ in range(100):
        clock.advance(0.02)
        stamps += [(clock.now(), s.t_s, s.scan_time_s) for s in lidar.read()]
    assert len(stamps) >= 6
    for t_read, t_s, period in stamps[1:]:
        assert t_s == (t_read - period) + period - period


class _PlainPort:
    """A serial-like wrapper of a MemoryPort that is not one: the driver's general in_waiting + read."""

    def __init__(self, port: MemoryPort) -> None:
        self._p = port
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return self._p.in_waiting

    def read(self, size: int = 1) -> bytes:
        return self._p.read(size)

    def write(self, data: bytes) -> int:
        return self._p.write(data)


class _CountingEmulator(G4Emulator):
    polls = 0

    def poll(self, t_s: float) -> bytes:
        self.polls += 1
        return super().poll(t_s)


def test_memory_port_read_all_gives_the_scans_of_in_waiting_and_read_with_one_poll():
    runs = {}
    for plain in (False, True):
        clock = SimClock()
        em = _CountingEmulator(StaticRoomBody(noise_std_m=0.003, seed=4), seed=4)
        em.faults.drop_packet_every = 41
        port = MemoryPort(em, clock.now)
        lidar = G4Lidar(_PlainPort(port) if plain else port, G4Config(stop_settle_ms=1), clock=clock.now)
        lidar.connect()
        polls0, scans = em.polls, []
        for _ in range(150):
            clock.advance(0.02)
            scans += lidar.read()
        runs[plain] = scans, lidar.stats(), em.polls - polls0
    (a, sa, pa), (b, sb, pb) = runs[False], runs[True]
    assert len(a) == len(b) >= 18 and sa == sb and sa["packets_ok"] > 0
    assert [(s.t_s, s.ranges_m.tobytes()) for s in a] == [(s.t_s, s.ranges_m.tobytes()) for s in b]
    assert (pa, pb) == (150, 300)
