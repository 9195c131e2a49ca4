"""The live programs and the operator's model folder (issue 9 items 3 and 6): the saved map goes
to the robot only from the lease holder; the robot's live map comes back into the model; a
failed relocalisation gives the operator's cognition a fresh perceptual GNG."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pacavatar.act.lease import ControlLease, LeaseClaim, redact
from pacavatar.bus import keys
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
from pacavatar.msgs import EventKind, OccupancyGrid, Pose2D, SlamMap, WheelCommand
from pacavatar.nodes.live import OperatorRunner, RobotRunner
from pacavatar.nodes.live.relocalise import FAILED, RobotMap
from pacavatar.nodes.live_config import OperatorLiveConfig, RobotLiveConfig
from pacavatar.nodes.model_store import OperatorModel, load_model, save_model
from pacavatar.perceive.slam.mapfile import SavedMap


def _saved(x0: float = 0.0) -> SavedMap:
    lo = np.zeros((40, 50), dtype=np.float32)
    lo[5, 5:45] = 3.0
    lo[10:30, 10:40] = -1.5
    return SavedMap(lo, (x0, 0.0), 0.05, np.array([[0.5, 0.5], [1.0, 0.6]]))


def test_the_lease_admits_a_saved_map_only_from_the_holder_in_time() -> None:
    lease = ControlLease()
    alice, bob = LeaseClaim("alice"), LeaseClaim("bob")
    prior = _saved().to_prior(1.0)
    assert not lease.admit_prior(replace(prior, claim=alice.claim), 1.0)  # nobody holds it
    assert lease.on_request(alice.request(1.0), 1.0).granted
    mine = replace(prior, claim=alice.claim)
    assert lease.admit_prior(mine, 1.05)
    for bad, now in (
        (replace(prior, claim=bob.claim), 1.1),  # another operator's
        (replace(prior, claim=""), 1.1),  # none
        (replace(prior, claim="é" * 32), 1.1),  # not a claim at all
        (mine, 5.0 + 1.0),  # a stale copy (a replay): t_s 1.0 at robot time 6.0
    ):
        assert not lease.admit_prior(bad, now)
    c = lease.counters
    assert c["prior_not_holder"] == 4 and c["time_past"] == 1 and lease.state(6.0)["refused"] == 5
    assert alice.claim not in str(redact(mine)) and redact(mine).claim == f"tag:{alice.tag}"


def test_the_robot_takes_a_saved_map_only_from_the_holder_and_goes_on() -> None:
    r = RobotRunner(RobotLiveConfig(lidar="none", camera="none"))
    r.build()
    published: list[tuple[str, object]] = []
    r._publish = lambda topic, msg: published.append((topic, msg))  # no bus in this test
    r.reloc.publish = r._publish
    holder, other = LeaseClaim("holder"), LeaseClaim("intruder")
    r.operator_alive = True
    r._handle(keys.CONTROL, holder.request(5.0), 5.0)
    r._handle(keys.CONTROL, holder.arm(5.0), 5.0)
    assert r.node.safety.state.armed
    prior = _saved().to_prior(5.1)
    assert not r._handle(keys.SLAM_PRIOR, replace(prior, claim=other.claim), 5.1)
    assert r.counters["prior_refused"] == 1 and r.lease.counters["prior_not_holder"] == 1
    assert r.reloc.map_id == "" and r.reloc.counters["priors_rx"] == 0  # never reached the relocaliser
    refusals = [m for t, m in published if t == keys.EVENTS and m.kind == EventKind.LEASE_REFUSED]
    assert refusals and "prior_not_holder" in refusals[-1].detail
    # the robot goes on: the holder still drives, and the holder's map is taken
    assert r._handle(keys.BASE_CMD, WheelCommand(t_s=5.1, seq=holder.seq_base + 1, right_pwm=50, left_pwm=50), 5.1)
    assert r.node.safety.state.armed and r.lease.state(5.1)["holder"] == "holder"
    r._handle(keys.SLAM_PRIOR, replace(prior, claim=holder.claim), 5.12)
    assert r.reloc.counters["priors_rx"] == 1 and r.reloc.map_id == prior.map_id
    assert r.reloc.state == FAILED  # (this robot runs no SLAM: nothing to relocalise, said so)
    r.reloc.close()


def _grid() -> OccupancyGrid:
    cells = np.full((60, 60), -1, dtype=np.int8)
    cells[5:55, 5:55] = 0
    cells[5, 5:55] = cells[54, 5:55] = 100
    cells[5:55, 5] = cells[5:55, 54] = 100
    cells[30, 30] = 40  # a cell in between
    return OccupancyGrid(data=cells, resolution_m=0.05, origin_xy=(-1.5, -1.5))


def test_the_robot_map_heard_on_the_bus_becomes_the_models_map() -> None:
    m = RobotMap(node_spacing_m=0.25)
    assert m.saved_map() is None
    m.on_map("not a map")
    for k in range(21):
        m.on_pose(Pose2D(t_s=k * 0.1, x_m=0.05 * k, y_m=0.0, theta_rad=0.0))
    m.on_map(SlamMap(t_s=2.0, grid=_grid()))
    s = m.saved_map()
    assert s is not None and s.node_xy.tolist() == [[0.0, 0.0], [0.25, 0.0], [0.5, 0.0], [0.75, 0.0], [1.0, 0.0]]
    back = s.occupancy()  # the same free, occupied, unknown and in-between cells as the robot's map
    assert back.origin_xy == _grid().origin_xy and np.array_equal(back.data, _grid().data)
    m.continues(np.array([[9.0, 9.0]]))  # relocalised: the saved trajectory first
    assert m.saved_map().node_xy[0].tolist() == [9.0, 9.0] and len(m.saved_map().node_xy) == 6


def _model_dir(tmp_path: Path) -> tuple[Path, int]:
    d = tmp_path / "model"
    platform = CognitivePlatform(CognitionConfig(), seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        platform.observe_free_space(40.0 + rng.uniform(-1, 1, (400, 2)))
        platform.flush()
    for _ in range(5):
        platform.observe_action(rng.uniform(-1, 1, (200, 2)))
        platform.flush()
    save_model(d, OperatorModel(platform=platform, slam_map=_saved(), sessions=1))
    return d, platform.perceptual.n_nodes


def test_operator_sends_the_map_as_the_holder_and_a_failed_relocalisation_resets_the_places(tmp_path) -> None:
    d, n_places = _model_dir(tmp_path)
    op = OperatorRunner(OperatorLiveConfig(http="", model_dir=str(d)))
    op.build()
    sent: list[tuple[str, object]] = []
    op._publish = lambda topic, msg: sent.append((topic, msg))  # no bus in this test
    cog = op.side.cognition
    handlers = dict(op.side.inputs())
    try:
        assert cog.node.platform.perceptual.n_nodes == n_places > 2
        now = time.monotonic()
        op.link.robot_alive, op.link.last_pong_s, op.link.offset_s = True, now, 100.0
        op._prior_step(now)
        assert sent == []  # the link is up but the robot has not granted this run the lease
        op.link.robot_status = {"lease": {"holder": "op", "tag": op.claim.tag}}
        op._prior_step(now)
        priors = [m for t, m in sent if t == keys.SLAM_PRIOR]
        assert len(priors) == 1 and priors[0].claim == op.claim.claim and priors[0].t_s == pytest.approx(now + 100.0)
        # the robot's map in the provisional frame is not learnt, not kept for the model
        op._handle(keys.SLAM_MAP, SlamMap(t_s=now, grid=_grid()), now, handlers)
        assert op.robot_map.latest is None
        # the robot says it did not find itself in the saved map
        reloc = {"map_id": op.prior.map_id, "state": FAILED, "reason": "no pose scores 0.55 or more"}
        op.link.robot_status = {**op.link.robot_status, "relocalisation": reloc}
        op._prior_step(now + 0.1)
        assert op.prior.outcome == FAILED
        assert cog.flush()
        p = cog.node.platform
        assert p.perceptual.n_nodes == 0 and p.action.n_nodes > 2  # the places go, the leans stay
        said = [m for t, m in op.inbox.wait(0.0) if t == keys.EVENTS]  # the cognition's event, to the loop
        assert [e.kind for e in said] == [EventKind.COGNITION_NEW_PERCEPTION]
        assert said[0].data["places_dropped"] == n_places and "no pose scores" in said[0].detail
        # now the robot's own map: learnt and kept
        op._handle(keys.SLAM_POSE, Pose2D(t_s=now, x_m=0.2, y_m=0.1, theta_rad=0.0), now, handlers)
        op._handle(keys.SLAM_MAP, SlamMap(t_s=now, grid=_grid()), now, handlers)
        for i in range(60):
            cog.step(1.0 + 0.02 * i, None, np.array([0.2, 0.4]))
            assert cog.flush()
        assert p.perceptual.n_nodes > 0 and np.abs(p.perceptual.nodes).max() < 1.5  # in the robot's map
    finally:
        cog.close()
    op.started = True
    assert op.save_model()
    back = load_model(d)
    assert back.sessions == 2 and back.slam_map.digest() != _saved().digest()
    assert back.slam_map.digest() == op.robot_map.saved_map().digest()  # the robot's live map ...
    assert back.slam_map.node_xy.tolist() == [[0.2, 0.1]]  # ... in its own frame (not the saved trajectory)
    assert back.platform.perceptual.n_nodes == p.perceptual.n_nodes


def test_a_restarted_robot_maps_in_a_new_frame_the_saved_map_goes_again(tmp_path) -> None:
    """A new boot id: the robot map kept for the model starts again and the saved map is sent to
    the new robot program; the places stay while they are the saved map's (the first robot was
    localised in it) and go when they were the first robot's own frame (it was not)."""
    d, _ = _model_dir(tmp_path)
    for first_outcome, kept in (("relocalised", True), (FAILED, False)):
        op = OperatorRunner(OperatorLiveConfig(http="", model_dir=str(d)))
        op.build()
        sent: list[tuple[str, object]] = []
        op._publish = lambda topic, msg, sent=sent: sent.append((topic, msg))  # no bus in this test
        cog = op.side.cognition
        try:
            now = time.monotonic()
            op.link.robot_alive, op.link.last_pong_s, op.link.offset_s, op.link.boot_id = True, now, 0.0, "boot1"
            lease = {"holder": "op", "tag": op.claim.tag}
            reloc = {"map_id": op.prior.map_id, "state": first_outcome, "reason": "no pose scores 0.55 or more"}
            op.link.robot_status = {"boot_id": "boot1", "lease": lease, "relocalisation": reloc}
            op._robot_restart_step(now)
            op._prior_step(now)
            assert op.prior.outcome == first_outcome and cog.flush()
            handlers = dict(op.side.inputs())
            op._handle(keys.SLAM_POSE, Pose2D(t_s=now, x_m=0.2, y_m=0.1, theta_rad=0.0), now, handlers)
            op._handle(keys.SLAM_MAP, SlamMap(t_s=now, grid=_grid()), now, handlers)  # the first robot's map
            for i in range(60):
                cog.step(1.0 + 0.02 * i, None, np.array([0.2, 0.4]))
                assert cog.flush()
            places = cog.node.platform.perceptual.n_nodes
            assert places > 0 and op.robot_map.latest is not None
            # the robot program restarts; its old status is still the last one heard
            op.link.boot_id, op.link.last_pong_s = "boot2", now + 1.0
            op._robot_restart_step(now + 1.0)
            assert op.robot_map.latest is None and op.prior.outcome == "" and op.prior.holds(keys.SLAM_MAP)
            n = len(sent)
            op._prior_step(now + 1.0)
            assert len(sent) == n  # the old robot's status names no lease of the new one: nothing sent yet
            op.link.robot_status = {"boot_id": "boot2", "lease": lease}
            op._prior_step(now + 1.1)
            assert [t for t, _ in sent[n:]] == [keys.SLAM_PRIOR, keys.EVENTS]  # the saved map, to the new robot
            assert cog.flush() and cog.node.platform.perceptual.n_nodes == (places if kept else 0)
        finally:
            cog.close()
