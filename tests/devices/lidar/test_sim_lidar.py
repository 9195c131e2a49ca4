"""SimLidar: scans straight from the body, on the G4 driver's grid and REP 117 conventions."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.lidar.g4 import G4Config
from pacavatar.devices.lidar.g4_codec import scan_grid
from pacavatar.devices.lidar.g4_emulator import StaticRoomBody
from pacavatar.devices.lidar.sim import SimLidar, SimLidarConfig


class ScriptedBody:
    """Ranges chosen per bearing to exercise every REP 117 case; records the query times."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        self.times.append(t_s)
        r = np.full(len(angles_rad), 2.0)
        r[angles_rad < -3.0] = np.nan  # no return
        r[(angles_rad > 0) & (angles_rad < 0.1)] = 20.0  # beyond 16 m
        r[(angles_rad > 1.0) & (angles_rad < 1.1)] = 0.1  # too close
        return r


def test_scan_rate_grid_and_times():
    clock = SimClock(5.0)
    body = ScriptedBody()
    lidar = SimLidar(body, clock.now, SimLidarConfig(scan_frequency_hz=8.0))
    assert lidar.read() == []  # not connected
    lidar.connect()
    clock.advance(0.1)
    assert lidar.read() == []
    clock.advance(0.9)
    scans = lidar.read()
    assert len(scans) == 8
    assert [s.t_s for s in scans] == pytest.approx(5.0 + np.arange(8) / 8.0)
    assert body.times == pytest.approx(5.0 + (np.arange(8) + 0.5) / 8.0)  # mid-revolution
    amin, inc = scan_grid(720)
    s = scans[0]
    assert (s.angle_min_rad, s.angle_increment_rad) == (amin, inc)
    assert s.ranges_m.dtype == np.float32 and len(s.ranges_m) == 720
    assert s.scan_time_s == 1 / 8.0
    clock.advance(0.01)
    assert lidar.read() == []
    assert lidar.stats()["scans"] == 8


def test_rep117_conventions():
    clock = SimClock()
    lidar = SimLidar(ScriptedBody(), clock.now)
    lidar.connect()
    clock.advance(0.2)
    s = lidar.read()[0]
    a = s.angles_rad
    r = s.ranges_m
    assert np.all(np.isnan(r[a < -3.0]))
    assert np.all(r[(a > 0) & (a < 0.1)] == np.inf)
    assert np.all(r[(a > 1.0) & (a < 1.1)] == -np.inf)
    assert np.all(r[(a > 2.0) & (a < 3.0)] == 2.0)


def test_defaults_match_the_g4_driver():
    g4, sim = G4Config(), SimLidarConfig()
    assert (sim.scan_frequency_hz, sim.angle_bins, sim.range_min_m, sim.range_max_m) == (
        g4.scan_frequency_hz,
        g4.angle_bins,
        g4.range_min_m,
        g4.range_max_m,
    )


def test_room_ranges_are_exact():
    clock = SimClock()
    body = StaticRoomBody(5.0, 4.0, 2.0, 1.5)
    lidar = SimLidar(body, clock)
    lidar.connect()
    clock.advance(0.2)
    s = lidar.read()[0]
    np.testing.assert_allclose(s.ranges_m, body.measure(0.0, s.angles_rad), rtol=1e-6)
    assert s.ranges_m[360] == pytest.approx(3.0)  # straight ahead (bin 360 is 0 rad)


def test_config_validation():
    with pytest.raises(ValueError):
        SimLidarConfig(scan_frequency_hz=0.0)
    with pytest.raises(ValueError):
        SimLidarConfig(angle_bins=2)
