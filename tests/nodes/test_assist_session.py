"""Obstacle assistance end to end: a simulated patient follows the line into a carton lying across it.

``off`` drives into the carton; ``stop`` and ``slow`` stop before it, keeping at least 5 cm between
the footprint and the carton (measured on the true trajectory, and as the robot reports it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.act.assist import MIN_GAP_M, AssistConfig
from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.nodes.session import Session
from pacavatar.record.reader import read_messages
from pacavatar.record.report import write_report

# a test course: the packaged ones keep their line clear of obstacles
SCENARIO = str(Path(__file__).parent / "data" / "corridor_obstacle.toml")
RADIUS_M = 0.17


def run(level: str, mcap: Path | None = None):
    cfg = SystemConfig(
        session=SessionConfig(
            duration_s=36.0,
            calib_lean_holds=1,  # the one-round calibration (16 s): 20 s of driving
            devices="sim",
            scenario=SCENARIO,
            run_slam=False,
            run_cognition=False,
            gaze="none",
            record_camera=False,
        ),
        assist=AssistConfig(level=level),
    )
    s = Session(cfg, mcap_path=mcap)
    return s, s.run()


def gap_to_carton_m(session: Session, poses: np.ndarray) -> float:
    """Smallest true distance from the footprint (disc) to the carton's outline over the run."""
    carton = next(o for o in session.scenario.obstacles if o.name == "carton")
    pts = np.asarray(carton.points, dtype=np.float64)
    best = math.inf
    for a, b in zip(pts, np.roll(pts, -1, axis=0)):
        ab = b - a
        u = np.clip(((poses - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = np.hypot(*(poses - (a + u[:, None] * ab)).T)
        best = min(best, float(d.min()))
    return best - RADIUS_M


@pytest.mark.slow
def test_off_drives_into_the_carton() -> None:
    s, r = run("off")
    assert r.metrics.collisions >= 1
    assert gap_to_carton_m(s, r.metrics.pose_array()[:, 1:3]) < 0.01
    assert r.metrics.assist_stops == 0 and r.metrics.assist_slow_downs == 0


@pytest.mark.slow
def test_stop_stops_before_the_carton_and_records_it(tmp_path: Path) -> None:
    mcap = tmp_path / "s.mcap"
    s, r = run("stop", mcap)
    m = r.metrics
    assert m.collisions == 0
    assert m.assist_stops >= 1
    assert gap_to_carton_m(s, m.pose_array()[:, 1:3]) >= MIN_GAP_M
    assert MIN_GAP_M <= m.min_clearance_m < 0.3  # it did come near, and stopped with the margin
    # the recording: the assistance status (with its minimum clearance) and its events
    status = [msg for topic, msg in read_messages(mcap, [keys.ROBOT_ASSIST])]
    assert status and status[-1]["level"] == "stop"
    assert status[-1]["min_clearance_m"] == pytest.approx(m.min_clearance_m)
    kinds = [msg.kind for topic, msg in read_messages(mcap, [keys.EVENTS])]
    assert "assist.stop_start" in kinds
    # the belt pulsed toward the carton (motor 0, at the front) while the robot stood before it
    assert any(p[0] > 1.0 and int(p[1][0]) == 255 for p in m.belt)
    html = write_report(tmp_path / "report.html", r).read_text(encoding="utf-8")
    assert "minimum clearance in the direction of travel" in html
    assert f"{m.min_clearance_m * 100:.1f} cm" in html


@pytest.mark.slow
def test_slow_slows_down_and_stops_before_the_carton() -> None:
    s, r = run("slow")
    m = r.metrics
    assert m.collisions == 0
    assert m.assist_slow_downs >= 1
    assert gap_to_carton_m(s, m.pose_array()[:, 1:3]) >= MIN_GAP_M
    assert MIN_GAP_M <= m.min_clearance_m < 0.3


def test_the_level_reaches_the_robot_from_both_programs() -> None:
    import argparse

    from pacavatar.cli import _session_overrides
    from pacavatar.clock import SimClock
    from pacavatar.config import ConfigError, load_config
    from pacavatar.nodes.assembly import build_robot
    from pacavatar.nodes.live_config import RobotLiveConfig, load_live_config

    cfg = load_config(None, _session_overrides(argparse.Namespace(assist="slow")))
    assert cfg.assist.level == "slow"
    assert SystemConfig().assist.level == "stop"  # the default
    live = load_live_config(RobotLiveConfig, None, {"assist.level": "off"}, "robot")
    side = build_robot(live.system_config(), SimClock(), lambda t, m: None)
    assert side.node.assist.config.level == "off"
    with pytest.raises(ConfigError, match="assist.level"):
        load_config(None, {"assist": {"level": "brake"}})


def test_without_a_scanner_the_assistance_is_off_and_says_so() -> None:
    from pacavatar.clock import SimClock
    from pacavatar.nodes.assembly import RobotDevices, build_robot

    got: list = []
    devices = RobotDevices(base="sim", lidar="none", camera="none")
    side = build_robot(SystemConfig(), SimClock(), lambda t, m: got.append((t, m)), devices)
    assert side.node.assist.config.level == "off"
    side.node.connect()
    side.node.tick_control()
    assert any(t == keys.EVENTS and m.kind == "assist.unavailable" for t, m in got)
