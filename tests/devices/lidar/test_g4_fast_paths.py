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
