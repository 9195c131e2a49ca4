"""The world's bodies pass the device conformance checkers of the simulated drivers (the path the
lockstep session uses: SimMobileBase over the Create2Body, SimLidar over the LidarBody)."""

from __future__ import annotations

from pacavatar.clock import SimClock
from pacavatar.devices.lidar.check import check_lidar
from pacavatar.devices.lidar.sim import SimLidar, SimLidarConfig
from pacavatar.devices.mobile_base.check import check_mobile_base
from pacavatar.devices.mobile_base.sim import SimMobileBase
from pacavatar.world.world import World

from .conftest import make_scenario


def lockstep(world: World, clock: SimClock):
    def advance(dt_s: float) -> None:
        clock.advance(dt_s)
        world.step(dt_s)

    return advance


def test_world_body_passes_check_mobile_base():
    sc = make_scenario()
    w = World(sc, seed=1)
    clock = SimClock()
    base = SimMobileBase(w.body, clock)
    summary = check_mobile_base(base, lockstep(w, clock))
    assert summary["implementation"] == "SimMobileBase"
    p = w.pose()
    assert (p.x_m, p.y_m, p.theta_rad) != sc.start_xy_theta  # the checker really drove it


def test_world_lidar_body_passes_check_lidar():
    w = World(make_scenario(), seed=1)
    clock = SimClock()
    lidar = SimLidar(w.lidar_body, clock, SimLidarConfig(scan_frequency_hz=7.0))
    report = check_lidar(lidar, lockstep(w, clock), duration_s=1.5)
    assert report.n_scans >= 9
    assert report.finite_fraction > 0.9  # the 20 m room is inside the 16 m range almost all round
