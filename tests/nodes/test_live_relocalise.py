"""Live relocalisation (nodes/live/relocalise.py): the operator's saved map on the bus, the robot's
search off its loop, and both live programs end to end (with the live cognition hearing gaze)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pacavatar.bus import codec, keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import EventKind, Pose2D, SlamPrior
from pacavatar.nodes.assembly import make_world
from pacavatar.nodes.live.relocalise import (
    COLLECTING,
    FAILED,
    RELOCALISED,
    SEARCHING,
    LiveRelocaliser,
    PriorSender,
)
from pacavatar.nodes.session import Session
from pacavatar.perceive.slam.mapfile import SavedMap
from pacavatar.perceive.slam.relocalise import GlobalLocaliser, RelocaliseConfig

SHORT_CALIBRATION = (  # the live operator's calibration in one short round (~10 s), so a 15 s run drives
    "[operator.session]\ncalib_empty_s = 0.5\ncalib_neutral_s = 2.0\ncalib_lean_s = 2.0\ncalib_lean_holds = 1\n"
)


def true_map(cfg: SystemConfig) -> SavedMap:
    """The simulated room's true map as a saved SLAM map in the world frame: walls seen (log-odds
    +3), the free floor (-2), everything behind the walls never observed (0)."""
    grid, origin, res = make_world(cfg).occupancy_grid(0.05)
    free = grid == 0
    near_free = np.zeros_like(free)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            near_free |= np.roll(np.roll(free, dy, axis=0), dx, axis=1)
    lo = np.where(free, -2.0, np.where(near_free, 3.0, 0.0)).astype(np.float32)
    return SavedMap(lo, (float(origin[0]), float(origin[1])), res, np.array([[2.0, 0.7]]))


def test_the_saved_map_crosses_the_wire_whole_and_bad_ones_are_refused() -> None:
    saved = true_map(SystemConfig())
    msg = saved.to_prior(1.5)
    frame = codec.encode(keys.SLAM_PRIOR, msg)
    assert len(frame) < saved.logodds.nbytes / 10  # compressed: a room is a few kB
    name, back = codec.decode(frame)
    assert name == "pacavatar.SlamPrior.v1"
    again = SavedMap.from_prior(back)
    assert np.array_equal(again.logodds, saved.logodds) and again.digest() == saved.digest() == msg.map_id
    assert again.origin_xy == saved.origin_xy and np.array_equal(again.node_xy, saved.node_xy)
    from dataclasses import replace

    for bad, why in (
        (replace(msg, width=msg.width + 1), "float32 values"),
        (replace(msg, logodds_zlib="not base64!"), "do not decode"),
        (replace(msg, map_id="0" * 16), "digest"),
        (replace(msg, height=100_000, width=100_000), "refused"),
        (replace(msg, node_xy_m=(1.0,)), "pairs"),
    ):
        with pytest.raises(ValueError, match=why):
            SavedMap.from_prior(bad)


def test_the_operator_sends_until_the_robot_says_and_holds_the_cognitions_slam_topics() -> None:
    saved = true_map(SystemConfig())
    sent: list[tuple[str, object]] = []
    s = PriorSender(saved, limit_bytes=1 << 20, resend_s=2.0)
    assert s.holds(keys.SLAM_POSE) and s.holds(keys.SLAM_MAP) and not s.holds(keys.OPERATOR_GAZE)
    s.step(0.0, False, {}, lambda t, m: sent.append((t, m)))
    assert sent == []  # no robot on the link: nothing sent
    s.step(1.0, True, {}, lambda t, m: sent.append((t, m)))
    assert [t for t, _ in sent] == [keys.SLAM_PRIOR, keys.EVENTS] and sent[1][1].kind == EventKind.SLAM_PRIOR_SENT
    s.step(2.0, True, {}, lambda t, m: sent.append((t, m)))
    assert len(sent) == 2  # not again before resend_s
    s.step(3.0, True, {"relocalisation": {"map_id": "another", "state": "idle"}}, lambda t, m: sent.append((t, m)))
    assert len(sent) == 3 and sent[2][0] == keys.SLAM_PRIOR  # the robot has not got it: again
    busy = {"relocalisation": {"map_id": s.map_id, "state": SEARCHING}}
    s.step(9.0, True, busy, lambda t, m: sent.append((t, m)))
    assert len(sent) == 3 and s.holds(keys.SLAM_POSE)
    s.step(9.1, True, {"relocalisation": {"map_id": s.map_id, "state": RELOCALISED}}, lambda t, m: None)
    assert s.outcome == RELOCALISED and not s.holds(keys.SLAM_POSE)
    # a map too large for the link is not sent, and says so
    small: list[tuple[str, object]] = []
    big = PriorSender(saved, limit_bytes=100)
    big.step(0.0, True, {}, lambda t, m: small.append((t, m)))
    assert [t for t, _ in small] == [keys.EVENTS] and small[0][1].kind == EventKind.SLAM_RELOCALISATION_FAILED
    assert big.outcome == "too large" and not big.holds(keys.SLAM_MAP)


def test_the_robot_finds_itself_in_the_saved_map_beside_its_loop_and_continues_in_its_frame(tmp_path) -> None:
    """A lockstep session stands in for the robot's loop: the saved map (the room's true map, in
    the world frame) is offered at the start, the search runs on the worker thread while the
    session goes on, and once taken in the robot's SLAM poses are world poses."""
    import pacavatar.world

    scenario = tmp_path / "elsewhere.toml"  # the robot put down far from the course's start, turned
    default = (Path(pacavatar.world.__file__).parent / "scenarios" / "default.toml").read_text()
    scenario.write_text(default + "\n[start]\nx_m = 1.3\ny_m = 3.4\ntheta_deg = 140.0\n")
    sc = SessionConfig(duration_s=8.0, devices="sim", run_cognition=False, scenario=str(scenario))
    cfg = SystemConfig(session=sc)
    session = Session(cfg)
    robot = session.robot
    events: list = []
    poses: dict[str, list[Pose2D]] = {keys.SLAM_POSE: [], keys.WORLD_POSE: []}
    session.bus.subscribe(keys.EVENTS, lambda t, ev: events.append(ev))
    for topic in poses:
        session.bus.subscribe(topic, lambda t, m: poses[t].append(m))
    reloc = LiveRelocaliser(session.bus.publish, RelocaliseConfig())
    robot.scan_hook = reloc.scan
    saved = true_map(cfg)
    reloc.offer("not a map", 0.0, robot)
    assert reloc.counters["priors_refused"] == 1 and reloc.state == "idle"

    # the search's kernels compiled (or loaded) here first, so that the search fits the session
    iy, ix = np.nonzero(saved.logodds > 0)
    GlobalLocaliser(saved).localise(np.stack([ix, iy], axis=1)[::50] * saved.resolution_m - 3.0)
    searching = []

    def pace(now: float, _next: float) -> None:
        if reloc.map_id == "":
            reloc.offer(saved.to_prior(now), now, robot)
        if reloc.state in (COLLECTING, SEARCHING):
            searching.append(now)  # the loop goes on while the worker decodes and searches
        reloc.poll(robot)

    session.run(pace=pace)
    reloc.close()
    assert searching
    kinds = [e.kind for e in events if e.kind.startswith("slam.reloc")]
    assert kinds == [EventKind.SLAM_RELOCALISED], (reloc.status(), [e.detail for e in events if "slam" in e.kind])
    st = reloc.status()
    assert st["state"] == RELOCALISED and st["map_id"] == saved.digest() and st["score"] > 0.55
    # after it, the SLAM pose is the world pose: the saved map's frame
    slam, truth = poses[keys.SLAM_POSE][-1], poses[keys.WORLD_POSE][-1]
    assert math.hypot(slam.x_m - truth.x_m, slam.y_m - truth.y_m) < 0.05
    assert abs(math.remainder(slam.theta_rad - truth.theta_rad, 2 * math.pi)) < math.radians(2.0)
    # the same map again changes nothing; without SLAM there is nothing to relocalise
    reloc.offer(saved.to_prior(9.0), 9.0, robot)
    assert reloc.state == RELOCALISED and reloc.counters["priors_rx"] == 1
    other = LiveRelocaliser(lambda t, m: events.append(m))
    other.offer(saved.to_prior(0.0), 0.0, type("NoSlam", (), {"slam": None})())
    assert other.state == FAILED and "no SLAM" in events[-1].detail
    small = LiveRelocaliser(lambda t, m: events.append(m), max_cells=1000)  # a map larger than the robot takes
    small.offer(saved.to_prior(0.0), 0.0, robot)
    small.close()
    small.poll(robot)
    assert small.state == FAILED and "refused" in events[-1].detail and small.counters["priors_refused"] == 1


@pytest.mark.slow
def test_live_operator_with_a_model_relocalises_the_robot_and_its_cognition_hears_gaze(tmp_path: Path) -> None:
    """``pacavatar operator --model DIR`` (a model holding a saved map) with ``pacavatar robot
    --slam``: the map reaches the robot, which localises in it at its start pose in the map's
    frame; the operator's cognition gets the robot's poses after that and its own gaze samples."""
    from pacavatar.nodes.live import run_live_demo
    from pacavatar.nodes.model_store import OperatorModel, load_model, save_model
    from pacavatar.record.reader import read_messages

    d = tmp_path / "model"
    saved = true_map(SystemConfig())
    save_model(d, OperatorModel(slam_map=saved, sessions=1))
    cfg = tmp_path / "short.toml"
    cfg.write_text(SHORT_CALIBRATION)
    out = tmp_path / "run"
    res = run_live_demo(
        out,
        duration_s=15.0,
        extra_operator=("--config", str(cfg), "--model", str(d), "--gaze", "sim"),
        extra_robot=("--camera", "none"),
    )
    logs = (out / "operator.log").read_text()[-2000:] + (out / "robot.log").read_text()[-2000:]
    assert res["ok"], logs
    op, rb = res["summaries"]["operator"], res["summaries"]["robot"]
    assert rb["relocalisation"]["state"] == RELOCALISED and rb["relocalisation"]["map_id"] == saved.digest(), logs
    assert op["relocalisation"] == {
        "map_id": saved.digest(),
        "sent": op["relocalisation"]["sent"],
        "outcome": RELOCALISED,
    }
    events = [m for _, m in read_messages(out / "robot.mcap", topics=[keys.EVENTS])]
    (ev,) = [e for e in events if e.kind.startswith("slam.reloc")]
    assert ev.kind == EventKind.SLAM_RELOCALISED
    assert math.hypot(ev.data["x_m"] - 2.0, ev.data["y_m"] - 0.7) < 0.05 and abs(ev.data["theta_rad"]) < 0.05
    # the operator recorded the map it sent; its cognition learnt the robot's map and heard its gaze
    sent = [m for _, m in read_messages(out / "operator.mcap", topics=[keys.SLAM_PRIOR])]
    assert sent and all(isinstance(m, SlamPrior) and m.map_id == saved.digest() for m in sent)
    cog = op["cognition"]
    assert cog["perceptual_nodes"] > 5 and cog["attentional_points"] > 0, cog
    # the map came from the lease holder, and no recording holds its secret claim
    got = [m for _, m in read_messages(out / "robot.mcap", topics=[keys.SLAM_PRIOR])]
    assert got and all(m.claim.startswith("tag:") for m in sent + got)
    assert rb["lease"]["counters"]["prior_not_holder"] == 0 and rb["counters"]["prior_refused"] == 0
    assert op["robot_map"]["maps"] >= 2 and op["robot_map"]["nodes"] >= 1, op["robot_map"]
    # the model now holds the robot's live map: the saved one continued in its frame, with the
    # saved trajectory and this session's
    after = load_model(d)
    assert after.sessions == 2 and after.slam_map.digest() != saved.digest()
    assert np.array_equal(after.slam_map.node_xy[: len(saved.node_xy)], saved.node_xy)
    assert len(after.slam_map.node_xy) > len(saved.node_xy)
    walls = _occupied_xy(saved)
    assert _occupied_at(after.slam_map, walls) > 0.9  # the saved map's walls are the live map's


def _occupied_xy(m: SavedMap) -> np.ndarray:
    iy, ix = np.nonzero(m.probability() > 0.65)
    return np.stack([m.origin_xy[0] + (ix + 0.5) * m.resolution_m, m.origin_xy[1] + (iy + 0.5) * m.resolution_m], 1)


def _occupied_at(m: SavedMap, xy: np.ndarray) -> float:
    """The share of the points ``xy`` that fall on occupied cells of ``m`` (outside it: not)."""
    cells = np.floor((xy - np.asarray(m.origin_xy)) / m.resolution_m).astype(int)
    h, w = m.shape
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
    occ = np.zeros(len(xy), dtype=bool)
    occ[inside] = m.probability()[cells[inside, 1], cells[inside, 0]] > 0.5
    return float(occ.mean())


@pytest.mark.slow
def test_live_robot_not_localised_gives_the_operators_cognition_a_fresh_perceptual_gng(tmp_path: Path) -> None:
    """The operator's model holds places learnt far from the room and a map of elsewhere: the
    robot is not localised, says so, and maps in its own frame; the operator's cognition drops
    the old places, learns the robot's map, and the model keeps the robot's map and the leans."""
    from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
    from pacavatar.nodes.live import run_live_demo
    from pacavatar.nodes.model_store import OperatorModel, load_model, save_model
    from pacavatar.record.reader import read_messages

    far = np.array([42.0, 42.0])
    platform = CognitivePlatform(CognitionConfig(), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        platform.observe_free_space(far + rng.uniform(-2, 2, (400, 2)))
        platform.observe_action(rng.uniform(-1, 1, (200, 2)))
        platform.flush()
    n_places, n_leans = platform.perceptual.n_nodes, platform.action.n_nodes
    lo = np.zeros((60, 80), dtype=np.float32)  # another room: one long wall and free floor
    lo[5, 5:75] = 3.0
    lo[10:50, 10:70] = -1.5
    elsewhere = SavedMap(lo, (40.0, 40.0), 0.05, np.array([[42.0, 42.0]]))
    d = tmp_path / "model"
    save_model(d, OperatorModel(platform=platform, slam_map=elsewhere, sessions=1))
    cfg = tmp_path / "short.toml"
    cfg.write_text(SHORT_CALIBRATION)
    out = tmp_path / "run"
    res = run_live_demo(
        out,
        duration_s=15.0,
        extra_operator=("--config", str(cfg), "--model", str(d)),
        extra_robot=("--camera", "none"),
    )
    logs = (out / "operator.log").read_text()[-2000:] + (out / "robot.log").read_text()[-2000:]
    assert res["ok"], logs
    op, rb = res["summaries"]["operator"], res["summaries"]["robot"]
    assert rb["relocalisation"]["state"] == FAILED, logs
    assert op["relocalisation"]["outcome"] == FAILED
    events = [m for _, m in read_messages(out / "operator.mcap", topics=[keys.EVENTS])]
    (ev,) = [e for e in events if e.kind == EventKind.COGNITION_NEW_PERCEPTION]
    assert ev.data["places_dropped"] == n_places and "not localised" in ev.detail
    after = load_model(d)
    assert after.sessions == 2
    p = after.platform
    assert p.perceptual.n_nodes > 2 and np.min(np.hypot(*(p.perceptual.nodes - far).T)) > 20.0
    assert p.action.n_nodes >= n_leans - 2  # the operator's leans kept
    # the robot's own map (in its frame, the room around its start), not the saved one
    assert after.slam_map.digest() != elsewhere.digest()
    assert np.all(np.abs(after.slam_map.node_xy) < 10.0) and len(after.slam_map.node_xy) >= 1
