"""The lidar conformance check: passes on SimLidar and on G4Lidar (MemoryPort and pty), and
fails, with a clear sentence, on lidars that break a rule."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.lidar.check import ConformanceError, check_lidar
from pacavatar.devices.lidar.g4 import G4Config, G4Lidar
from pacavatar.devices.lidar.g4_emulator import G4Emulator, StaticRoomBody
from pacavatar.devices.lidar.sim import SimLidar
from pacavatar.devices.transport import MemoryPort, PtyEmulator
from pacavatar.msgs import LaserScan


def test_sim_lidar_passes():
    clock = SimClock()
    report = check_lidar(SimLidar(StaticRoomBody(), clock.now), clock.advance)
    assert report.n_scans == 14 and report.n_bins == 720 and report.finite_fraction == 1.0


def test_g4_over_memory_port_passes():
    clock = SimClock()
    em = G4Emulator(StaticRoomBody(), scan_frequency_hz=9.4)
    lidar = G4Lidar(MemoryPort(em, clock.now), G4Config(scan_frequency_hz=8.0, stop_settle_ms=2), clock=clock.now)
    report = check_lidar(lidar, clock.advance)
    assert report.expected_rate_hz == 8.0
    assert abs(report.n_scans - 16) <= 1
    assert em.commands_while_scanning == []


@pytest.mark.timeout(30)
def test_g4_over_pty_passes():
    with PtyEmulator(G4Emulator(StaticRoomBody())) as pty:
        report = check_lidar(G4Lidar(pty.path), time.sleep, duration_s=1.0, step_s=0.02, now=time.monotonic)
        assert report.n_scans >= 5
        assert pty.error is None


class FakeLidar(Lidar):
    """A lidar that breaks one rule on demand."""

    def __init__(self, clock: SimClock, **broken) -> None:
        super().__init__()
        self.clock = clock
        self.broken = broken
        self.n = 0
        self.t_next = 0.0
        self.config = dataclasses.make_dataclass("C", [("scan_frequency_hz", float, 7.0)])()

    def connect(self) -> None:
        self.t_next = self.clock.now() + 1 / 7.0

    def disconnect(self) -> None:
        pass

    def read(self) -> list[LaserScan]:
        out = []
        rate = self.broken.get("rate_hz", 7.0)
        while self.clock.now() >= self.t_next:
            r = np.full(360, 2.0, np.float32)
            if "too_far" in self.broken:
                r[0] = 30.0
            inc = -np.pi / 180 if "clockwise" in self.broken else np.pi / 180
            t = 1.0 if "frozen_time" in self.broken else self.t_next - 1 / 7.0
            if "stretched_time" in self.broken:
                t *= 2.0
            out.append(LaserScan(t, -np.pi, inc, r, 0.1, 16.0, 1 / 7.0))
            self.n += 1
            self.t_next += 1 / rate
        return out

    def stats(self) -> dict:
        return {"scans": -self.n if "shrinking" in self.broken else self.n}


def test_fake_lidar_passes_when_nothing_is_broken():
    clock = SimClock()
    check_lidar(FakeLidar(clock), clock.advance)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        ({"clockwise": True}, "angle_increment_rad must be > 0"),
        ({"rate_hz": 3.0}, r"scans in 2\.000 s, expected about 14\.0"),
        ({"frozen_time": True}, "t_s must increase"),
        ({"stretched_time": True}, "3.50 Hz apart on average"),
        ({"too_far": True}, "outside"),
        ({"shrinking": True}, "went down"),
    ],
)
def test_check_catches_broken_lidars(broken, message):
    clock = SimClock()
    with pytest.raises(ConformanceError, match=message):
        check_lidar(FakeLidar(clock, **broken), clock.advance)
