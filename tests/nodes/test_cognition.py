"""The cognition node in a session: the coding regime, the held-out prediction scores, the
response time measured in the calibration, gaze as attentional points, and the report's rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pacavatar.bus import keys
from pacavatar.bus.local import LocalBus
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import CenterOfGravity, Event, Phase, Pose2D
from pacavatar.nodes.assembly import CogGate
from pacavatar.nodes.cognition import CognitionNode
from pacavatar.nodes.session import Session
from pacavatar.perceive.freespace import free_space
from pacavatar.perceive.slam.grid import OccupancyGrid
from pacavatar.record.report import _cognition_rows


@pytest.fixture(scope="module")
def two_sessions():
    """Two 40-s sessions of one operator; the second starts from the first one's platform."""
    cfg = SystemConfig(
        session=SessionConfig(
            calib_lean_holds=1, duration_s=40.0, seed=3, profile="essential_tremor", devices="sim", record_camera=False
        )
    )
    first = Session(cfg).run()
    node = CognitionNode(cfg.cognition, seed=3, platform=first.cognition.platform)
    second = Session(cfg, cognition=node).run()
    return first, second


@pytest.mark.slow
def test_the_network_codes_place_and_lean_while_driving(two_sessions) -> None:
    _, second = two_sessions
    a = second.cognition.platform.activity()
    assert a["steps"] > 1000
    # saturated (e5ff54a): 99 % of the action neurons and 13 % of the perceptual ones per step
    assert 0.0 < a["perceptual_active_fraction"] < 0.02
    assert 0.0 < a["action_active_fraction"] < 0.15
    assert a["perceptual_coded_share"] > 0.99 and a["action_coded_share"] > 0.99


@pytest.mark.slow
def test_prediction_is_scored_against_both_peers_every_session(two_sessions) -> None:
    first, second = two_sessions
    for r in (first, second):
        s = r.cognition.prediction_scores()
        assert set(s) == {"prediction_rmse", "constant_rmse", "knn_rmse", "n_scored"}
        assert s["n_scored"] > 12  # one instant a second over the ~24 s of driving
        assert all(math.isfinite(s[k]) and 0.0 < s[k] < 1.0 for k in ("prediction_rmse", "constant_rmse", "knn_rmse"))
    # the k-NN peer of the second session learns from the first session's samples too
    assert len(second.cognition.platform.association_samples) > len(first.cognition.scorer.samples) // 2
    s2 = second.cognition.prediction_scores()
    assert s2["prediction_rmse"] < s2["constant_rmse"]  # the association knows the places


@pytest.mark.slow
def test_response_time_and_attention_come_from_the_session(two_sessions) -> None:
    first, _ = two_sessions
    cog = first.cognition
    assert 0.2 < cog.reaction.reaction_s < 1.0  # measured in the calibration, never read
    assert cog.n_attentional_points > 5  # fixations on the floor ahead, in the map
    assert cog.attention is not None
    _t, xy = cog.attention
    assert np.all(np.isfinite(xy)) and np.hypot(*(xy - cog.place)) < 3.0
    rows = dict(_cognition_rows(first))
    assert "action neurons while driving" in rows and "lean prediction RMSE (1-s mean lean ahead)" in rows
    assert "% active per step" in rows["perceptual neurons while driving"]


class _CountingNode(CognitionNode):
    """Counts the centres of gravity the bus hands it."""

    def __init__(self) -> None:
        super().__init__(seed=0)
        self.cogs = 0

    def on_message(self, topic: str, msg: object) -> None:
        self.cogs += topic == keys.OPERATOR_COG
        super().on_message(topic, msg)


def test_the_centre_of_gravity_reaches_the_node_only_while_calibrating() -> None:
    """``CogGate`` (the assembly's input of the cognition, both schedulers): the 100 Hz operator/cog
    is delivered from a calibration phase to drive and again from a later calibration phase, and
    the response time is the one of an ungated node."""
    bus, gated, ungated = LocalBus(), _CountingNode(), _CountingNode()
    gate = CogGate(gated.on_message)
    for topic in gated.topics:
        bus.subscribe(topic, gate)
        bus.subscribe(topic, ungated.on_message)

    def phase(t: float, name: str) -> None:
        bus.publish(keys.EVENTS, Event(t_s=t, kind="operator.phase", detail=name, data={"duration_s": 3.0}))

    def cogs(t0: float, t1: float, y_m: float) -> None:
        for t in np.arange(t0, t1, 0.01):
            bus.publish(keys.OPERATOR_COG, CenterOfGravity(t_s=float(t), x_m=0.0, y_m=y_m, total_load=1.0))

    cogs(0.0, 1.0, 0.0)  # before any instruction: nobody listens
    assert gated.cogs == 0
    phase(1.0, Phase.NEUTRAL)
    cogs(1.0, 2.0, 0.0)
    phase(2.0, Phase.FORWARD)
    cogs(2.0, 2.3, 0.0)
    cogs(2.3, 5.0, 0.05)  # the lean reached 0.3 s after the instruction
    phase(5.0, Phase.DRIVE)
    n_calibration = gated.cogs
    assert n_calibration == 400
    cogs(5.0, 7.0, 0.02)
    assert gated.cogs == n_calibration and ungated.cogs == 100 + n_calibration + 200
    assert (gate.passed, gate.held) == (n_calibration, 300)
    phase(7.0, Phase.NEUTRAL)  # a new calibration
    cogs(7.0, 7.5, 0.0)
    assert gated.cogs == n_calibration + 50
    assert 0.2 < gated.reaction.reaction_s < 0.5
    assert gated.reaction.reaction_s == ungated.reaction.reaction_s
    assert gated.reaction.responses_s == ungated.reaction.responses_s


def test_a_map_equal_to_the_last_one_reuses_its_free_space() -> None:
    """The free-space mask is computed again only for a grid that differs from the last one (data,
    resolution or origin), and is always the mask of the grid at hand."""
    node = CognitionNode(seed=0)
    d = np.full((30, 30), -1, dtype=np.int8)
    d[5:25, 5:25] = 0
    a = OccupancyGrid(d.copy(), 0.05, (0.0, 0.0))
    first = node._free_mask(a)
    assert node._free_mask(OccupancyGrid(d.copy(), 0.05, (0.0, 0.0))) is first
    d[10:12, 10:12] = 100  # an obstacle seen
    for g in (
        OccupancyGrid(d, 0.05, (0.0, 0.0)),
        OccupancyGrid(a.data, 0.05, (0.1, 0.0)),
        OccupancyGrid(a.data, 0.04, (0.1, 0.0)),
    ):
        m = node._free_mask(g)
        assert m is not first and np.array_equal(m, free_space(g))
    assert not np.array_equal(node._free_mask(OccupancyGrid(d, 0.05, (0.0, 0.0))), first)


def test_the_pose_nearest_a_fixation_is_the_one_argmin_picks() -> None:
    """``_pose_near`` (a bisection of the kept poses' ascending times) returns the pose ``argmin
    |t - tm|`` over all of them returns, the first of equally near ones: repeated stamps, queries
    on, between and beyond them, non-finite ones, and poses whose clock went back."""
    node = CognitionNode()
    rng = np.random.default_rng(3)

    def by_argmin(tm: float) -> tuple[float, ...]:
        poses = np.array(node._poses)
        return tuple(poses[int(np.argmin(np.abs(poses[:, 0] - tm)))].tolist())

    t = np.sort(np.round(rng.uniform(0.0, 5.0, 150), 1))  # repeated stamps; more than the 100 kept
    for k, tk in enumerate(t):
        node._pose(Pose2D(t_s=float(tk), x_m=float(k), y_m=0.0, theta_rad=0.0))
    kept = np.array(node._poses)[:, 0]
    queries = [*np.round(rng.uniform(-1.0, 6.0, 300), 2), *kept, *(0.5 * (kept[1:] + kept[:-1]))]
    queries += [math.nan, math.inf, -math.inf]
    assert node._poses_sorted
    for tm in queries:
        assert node._pose_near(float(tm)) == by_argmin(float(tm))
    node._pose(Pose2D(t_s=1.0, x_m=-1.0, y_m=0.0, theta_rad=0.0))  # the clock went back
    assert not node._poses_sorted
    for tm in queries:
        assert node._pose_near(float(tm)) == by_argmin(float(tm))
