"""The model as the session started (the anticipation's prior, ``CognitionNode._prior_at``): none in a
first session; in a later one it keeps what earlier sessions learnt while the live association
follows this session's leans."""

from __future__ import annotations

import numpy as np

from pacavatar.bus import keys
from pacavatar.learn.platform import CognitionConfig
from pacavatar.msgs import Pose2D
from pacavatar.nodes.cognition import CognitionNode


def _drive(node: CognitionNode, lean: tuple[float, float], t0: float, seconds: float) -> float:
    """The robot creeps east along y = 1 m from x = 1 m, the operator leaning ``lean``; 50 Hz."""
    rng = np.random.default_rng(0)
    node.platform.observe_free_space(rng.uniform((0.0, 0.0), (3.0, 2.0), (2000, 2)))
    node.reaction.reaction_s = 0.5
    t = t0
    for k in range(int(seconds * 50)):
        t = t0 + k * 0.02
        node.on_message(keys.SLAM_POSE, Pose2D(t, 1.0 + 0.02 * k / 50, 1.0, 0.0))
        node.step(t, node.place, np.array(lean))
    return t


def test_prior_is_empty_in_a_first_session_and_frozen_in_the_next() -> None:
    first = CognitionNode(CognitionConfig(), seed=1)
    _drive(first, (-0.4, 0.5), 0.0, 10.0)
    assert first._prior is None  # a first session has nothing from before
    assert first.step(10.1, first.place, np.array([-0.4, 0.5])).prediction.prior_ahead_confidence == 0.0
    here = np.array([1.1, 1.0])
    learnt = first.platform.predict(here, activity=False)
    assert learnt.confidence > 0.1 and learnt.nx < -0.2

    second = CognitionNode(CognitionConfig(), seed=1, platform=first.platform)  # the next session
    _drive(second, (0.4, 0.5), 0.0, 10.0)  # now the operator leans the other way at the same places
    assert second._prior is not None
    live, prior = second.platform.predict(here, activity=False), second._prior_at(here)
    assert live.nx > 0.2  # the live association follows this session
    assert prior.nx < -0.2 and prior.confidence > 0.1  # the prior keeps what the first session learnt
    p = second.step(10.1, second.place, np.array([0.4, 0.5])).prediction
    assert p.prior_ahead_confidence > 0.1 and p.prior_ahead_nx < -0.2
