"""A returning session whose robot is not localised in the saved map (issue 9 item 3): the places
learnt in the saved map's frame are dropped and a fresh perceptual GNG learns the new map; the
operator's leans (the action GNG, its neurons and their weights) and the calibration stay."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.bus import keys
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.learn.platform import CognitionConfig, CognitivePlatform
from pacavatar.msgs import Event, EventKind
from pacavatar.nodes.cognition import CognitionNode
from pacavatar.nodes.model_store import OperatorModel, load_model, save_model
from pacavatar.nodes.session import Session
from pacavatar.perceive.pressure import MatCalibration, OperatorCalibration
from pacavatar.perceive.slam.mapfile import SavedMap

FAR = np.array([42.0, 42.0])  # where the old frame's places are: nowhere near the simulated room


def _learnt_far_away(seed: int = 0, steps: int = 600) -> CognitivePlatform:
    """A platform that learnt places around FAR and leans that depend on them."""
    cog = CognitivePlatform(CognitionConfig(), seed=seed)
    rng = np.random.default_rng(seed)
    for k in range(steps):
        t = 0.02 * k
        xy = FAR + np.array([1.5 * np.cos(0.3 * t), 1.5 * np.sin(0.3 * t)])
        if k % 50 == 0:
            cog.observe_free_space(FAR + rng.uniform(-2.0, 2.0, (100, 2)))
        lean = np.array([np.sin(0.3 * t), 0.5]) + rng.normal(0.0, 0.02, 2)
        cog.observe_action(lean)
        cog.step(t, xy, lean)
        cog.association_samples.append((float(xy[0]), float(xy[1]), float(lean[0]), float(lean[1])))
    return cog


def _action_weights(p: CognitivePlatform) -> tuple[np.ndarray, np.ndarray]:
    """The action neurons' ids and the weights among them."""
    snap = p.snapshot()
    ids = np.sort(snap["action_neurons"])
    idx = np.searchsorted(snap["neuron_ids"], ids)
    return ids, snap["weights"][np.ix_(idx, idx)]


def test_a_failed_relocalisation_gives_the_cognition_a_fresh_perceptual_gng() -> None:
    platform = _learnt_far_away()
    n_places = platform.perceptual.n_nodes
    action_nodes = platform.action.nodes.copy()
    ids, w = _action_weights(platform)
    assert n_places > 10 and platform.action.n_nodes > 3 and len(platform.association_samples) > 0
    events: list[Event] = []
    node = CognitionNode(platform=platform, publish=lambda topic, m: events.append(m) if topic == keys.EVENTS else None)
    node._take_prior()  # anticipation's frozen copy of the loaded model: the same places, in the old frame
    old_place = platform.perceptual.nodes[0].copy()
    assert node._prior_at(old_place).confidence > 0
    failed = Event(t_s=3.0, kind=EventKind.SLAM_RELOCALISATION_FAILED, detail="no pose scores 0.55", source="robot")
    node.on_message(keys.EVENTS, failed)
    p = node.platform
    assert p.perceptual.n_nodes == 0 and len(p.association_samples) == 0
    assert node._prior_at(old_place).confidence == 0.0  # the frozen copy went with them
    assert p.snn.n_neurons == len(ids)  # only the action neurons are left ...
    assert np.array_equal(p.action.nodes, action_nodes)  # ... with the operator's leans
    ids2, w2 = _action_weights(p)
    assert np.array_equal(ids2, ids) and np.array_equal(w2, w)
    (ev,) = [e for e in events if e.kind == EventKind.COGNITION_NEW_PERCEPTION]
    assert ev.data["places_dropped"] == n_places and "no pose scores" in ev.detail and ev.source == "cognition"
    # each call is another new frame (the live operator's restarted robot): what was learnt since goes too
    p.observe_free_space(np.random.default_rng(1).uniform(-1.0, 1.0, (200, 2)))
    p.flush()
    learnt = p.perceptual.n_nodes
    node.on_message(keys.EVENTS, failed)
    assert learnt > 0 and p.perceptual.n_nodes == 0 and len(events) == 2 and node.new_frames == 2
    assert events[1].data["places_dropped"] == learnt and np.array_equal(p.action.nodes, action_nodes)
    # and the platform steps on with the new places (neurons follow the fresh GNG)
    p.observe_free_space(np.random.default_rng(2).uniform(-1.0, 1.0, (200, 2)))
    for k in range(100):
        st = p.step(10.0 + 0.02 * k, np.array([0.2, 0.1]), np.array([0.3, 0.1]))
    assert st.active_perceptual.size > 0 and p.snn.n_neurons == len(ids) + p.perceptual.n_nodes


@pytest.mark.slow
def test_demo_not_relocalised_in_the_saved_map_learns_the_new_map_from_scratch(tmp_path) -> None:
    """The lockstep demo with a model whose saved map is of another room: the robot is not
    localised, SLAM starts a new map, and the cognition drops the old frame's places (on
    today's code before the fix, the perceptual GNG kept its nodes around FAR)."""
    d = tmp_path / "model"
    platform = _learnt_far_away()
    n_actions = platform.action.n_nodes
    lo = np.zeros((60, 80), dtype=np.float32)  # another room: one long wall and free floor
    lo[5, 5:75] = 3.0
    lo[10:50, 10:70] = -1.5
    calib = OperatorCalibration(neutral_x_m=0.01, range_back_m=0.04, dead_zone=0.1)
    save_model(
        d,
        OperatorModel(
            platform=platform,
            mat_calibration=MatCalibration(),
            operator_calibration=calib,
            slam_map=SavedMap(lo, (40.0, 40.0), 0.05, np.array([[42.0, 42.0]])),
            sessions=1,
        ),
    )
    short = {"calib_empty_s": 0.5, "calib_neutral_s": 2.0, "calib_lean_s": 1.5}  # driving from 9.5 s on
    cfg = SystemConfig(session=SessionConfig(duration_s=20.0, devices="sim", **short))
    s = Session(cfg, model_dir=d)
    events: list[Event] = []
    s.bus.subscribe(keys.EVENTS, lambda topic, ev: events.append(ev))
    s.run()
    kinds = [e.kind for e in events]
    assert EventKind.SLAM_RELOCALISATION_FAILED in kinds, kinds
    (ev,) = [e for e in events if e.kind == EventKind.COGNITION_NEW_PERCEPTION]
    assert ev.data["places_dropped"] > 10
    p = s.cognition.platform
    assert p.perceptual.n_nodes > 5  # the new map's places ...
    assert np.min(np.hypot(*(p.perceptual.nodes - FAR).T)) > 20.0  # ... and none of the old frame's
    assert p.action.n_nodes >= n_actions - 2  # the operator's leans go on
    saved = load_model(d)
    assert saved.sessions == 2 and np.min(np.hypot(*(saved.platform.perceptual.nodes - FAR).T)) > 20.0
    assert saved.operator_calibration is not None  # this session's calibration (it recalibrated)
