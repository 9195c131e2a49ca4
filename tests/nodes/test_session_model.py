"""Learning across sessions: two consecutive sessions with one model folder (Session, CLI)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

import pacavatar.world
from pacavatar.bus import keys
from pacavatar.cli import main
from pacavatar.config import SystemConfig, from_dict
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
from pacavatar.msgs import Event, EventKind
from pacavatar.nodes.model_store import OperatorModel, load_model, save_model
from pacavatar.nodes.session import Session
from pacavatar.perceive.slam.geometry import relative, wrap_angle
from pacavatar.perceive.slam.mapfile import SavedMap


def _tree(d):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


@pytest.mark.parametrize("damage", ["truncate", "newer"])
def test_demo_with_a_corrupted_model_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, damage) -> None:
    d = tmp_path / "model"
    cog = CognitivePlatform(CognitionConfig(), seed=0)
    cog.observe_free_space(np.random.default_rng(0).uniform(-1, 1, (50, 2)))
    cog.flush()
    save_model(d, OperatorModel(platform=cog, sessions=1))
    if damage == "truncate":
        raw = (d / "platform.npz").read_bytes()
        (d / "platform.npz").write_bytes(raw[:100])
    else:
        m = (d / "manifest.json").read_text().replace('"format_version": 1', '"format_version": 2')
        (d / "manifest.json").write_text(m)
    before = _tree(d)
    out = tmp_path / "run"
    rc = main(["demo", "--out", str(out), "--model", str(d), "--devices", "sim", "--duration", "30", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and str(d) in err
    assert ("platform.npz" in err) if damage == "truncate" else ("newer pacavatar" in err)
    assert not out.exists()
    assert _tree(d) == before and sorted(p.name for p in tmp_path.iterdir()) == ["model"]


@pytest.mark.slow
def test_second_session_starts_from_the_first_ones_model(tmp_path, capsys) -> None:
    d = tmp_path / "healthy-default"
    short = tmp_path / "short.toml"  # the one-round calibration (16 s), so the 30 s session drives
    short.write_text("[session]\ncalib_lean_holds = 1\n")
    rc = main(
        [
            "demo",
            "--config",
            str(short),
            "--out",
            str(tmp_path / "run1"),
            "--model",
            str(d),
            "--devices",
            "sim",
            "--duration",
            "30",
            "--no-progress",
        ]
    )
    assert rc == 0 and f"model:     {d}" in capsys.readouterr().out
    first = load_model(d)
    assert first is not None and first.sessions == 1
    assert (
        first.platform.perceptual.n_nodes > 5 and first.slam_map is not None and first.operator_calibration is not None
    )

    # session 2: the robot put down elsewhere in the room, turned (the scenario's [start]); the map
    # frame is session 1's start (2.0, 0.7) m facing east
    start2 = (1.3, 3.4, 140.0)
    scenario = tmp_path / "elsewhere.toml"
    default = (Path(pacavatar.world.__file__).parent / "scenarios" / "default.toml").read_text()
    scenario.write_text(default + f"\n[start]\nx_m = {start2[0]}\ny_m = {start2[1]}\ntheta_deg = {start2[2]}\n")
    cfg = from_dict(
        SystemConfig,
        {"session": {"duration_s": 24.0, "devices": "sim", "scenario": str(scenario), "calib_lean_holds": 1}},
    )
    s = Session(cfg, model_dir=d)
    # built from the first session's model, not from scratch
    p = s.cognition.platform
    assert np.array_equal(p.perceptual.nodes, first.platform.perceptual.nodes)
    assert np.array_equal(p.snn.weights, first.platform.snn.weights)
    events = []
    s.bus.subscribe(keys.EVENTS, lambda topic, ev: events.append(ev))
    s.run()
    kinds = [e.kind for e in events if e.kind.startswith("slam.reloc")]
    assert kinds == ["slam.relocalised"]
    reloc = next(e for e in events if e.kind == "slam.relocalised")
    truth = relative(np.array([2.0, 0.7, 0.0]), np.array([start2[0], start2[1], np.radians(start2[2])]))
    got = np.array([reloc.data["x_m"], reloc.data["y_m"], reloc.data["theta_rad"]])
    assert np.hypot(*(got[:2] - truth[:2])) < 0.05, (got, truth)  # 2.8 m away, turned 140 deg
    assert abs(wrap_angle(got[2] - truth[2])) < np.radians(1.0)

    second = load_model(d)
    assert second.sessions == 2
    assert second.platform.perceptual.n_samples_seen > first.platform.perceptual.n_samples_seen
    assert len(second.slam_map.node_xy) > len(first.slam_map.node_xy)


@pytest.mark.slow
def test_a_map_as_heard_on_the_bus_relocalises_the_next_session(tmp_path) -> None:
    """What the live operator saves is the robot's map as ``slam/map`` carries it (an occupancy
    grid): the next session, put down 2.8 m away and turned 140 deg, still finds itself in it."""
    d = tmp_path / "model"
    short = {"calib_empty_s": 0.5, "calib_neutral_s": 2.0, "calib_lean_s": 1.5}
    Session(from_dict(SystemConfig, {"session": {"duration_s": 30.0, "devices": "sim", **short}}), model_dir=d).run()
    m = load_model(d)
    heard = SavedMap.from_occupancy(m.slam_map.occupancy(), m.slam_map.node_xy)
    assert np.array_equal(heard.probability() > 0.65, m.slam_map.probability() > 0.65)  # the same walls
    m.slam_map = heard
    save_model(d, m)
    start = (1.3, 3.4, 140.0)
    scenario = tmp_path / "elsewhere.toml"
    default = (Path(pacavatar.world.__file__).parent / "scenarios" / "default.toml").read_text()
    scenario.write_text(default + f"\n[start]\nx_m = {start[0]}\ny_m = {start[1]}\ntheta_deg = {start[2]}\n")
    cfg = {"session": {"duration_s": 6.0, "devices": "sim", "scenario": str(scenario), **short}}
    s = Session(from_dict(SystemConfig, cfg), model_dir=d)
    events: list[Event] = []
    s.bus.subscribe(keys.EVENTS, lambda topic, ev: events.append(ev))
    s.run()
    (ev,) = [e for e in events if e.kind.startswith("slam.reloc")]
    assert ev.kind == EventKind.SLAM_RELOCALISED, ev.detail
    truth = relative(np.array([2.0, 0.7, 0.0]), np.array([start[0], start[1], np.radians(start[2])]))
    assert np.hypot(ev.data["x_m"] - truth[0], ev.data["y_m"] - truth[1]) < 0.06
    assert abs(wrap_angle(ev.data["theta_rad"] - truth[2])) < np.radians(1.0)
