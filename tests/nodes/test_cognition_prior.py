"""The model as the session started (the anticipation's prior, ``CognitionNode._prior_at``): none in a
first session; in a later one it keeps what earlier sessions learnt while the live association
follows this session's leans."""

from __future__ import annotations

import math

import numpy as np
import pytest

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


def _samples(lean_nx: float, x0: float, x1: float, step_m: float = 0.008) -> np.ndarray:
    """One pass east along y = 1 m from x0 to x1, a (x, y, nx, ny) sample every ``step_m`` (0.1 s at 8 cm/s)."""
    x = np.arange(x0, x1, step_m)
    return np.column_stack([x, np.ones_like(x), np.full_like(x, lean_nx), np.full_like(x, 0.5)])


def test_the_prior_from_samples_is_the_lean_made_there_with_the_confidence_of_the_passes() -> None:
    """(b)'s prior with ``prior_from_samples``: the kernel-weighted mean of the leans earlier sessions
    made near the place (the place code's width), confident n / (n + 1) after n passes over it."""
    node = CognitionNode(CognitionConfig(), seed=1)
    sigma = node.platform.config.place_sigma_m
    # a first session turned left (-0.2) on its first 3 m, right (+0.3) from 3 m on
    one = np.concatenate([_samples(-0.2, 0.0, 3.0), _samples(0.3, 3.0, 6.0)])
    node._take_prior_samples(one)
    assert node._prior_samples is not None
    _, mass_per_pass, s, _ = node._prior_samples
    assert s == sigma and mass_per_pass == pytest.approx(math.sqrt(2 * math.pi) * sigma / 0.008, rel=0.01)
    left = CognitionNode._prior_from_samples(np.array([1.5, 1.0]), *node._prior_samples)
    assert left.nx == pytest.approx(-0.2, abs=1e-3) and left.ny == pytest.approx(0.5, abs=1e-6)
    assert left.confidence == pytest.approx(0.5, abs=0.02)  # one pass
    right = CognitionNode._prior_from_samples(np.array([4.5, 1.0]), *node._prior_samples)
    assert right.nx == pytest.approx(0.3, abs=1e-3)
    edge = CognitionNode._prior_from_samples(np.array([3.0, 1.0]), *node._prior_samples)
    assert edge.nx == pytest.approx(0.05, abs=0.01)  # half of each
    beside = CognitionNode._prior_from_samples(np.array([1.5, 1.0 + 2 * sigma]), *node._prior_samples)
    assert beside.confidence < 0.15 and beside.nx == pytest.approx(-0.2, abs=1e-3)  # far from the path: little evidence
    nowhere = CognitionNode._prior_from_samples(np.array([50.0, 50.0]), *node._prior_samples)
    assert nowhere.confidence == 0.0
    # a second session over the first half, leaning -0.4 there: the mean of both, two passes (the jump back to
    # x = 0 between the sessions is not counted as driving)
    node._take_prior_samples(np.concatenate([one, _samples(-0.4, 0.0, 3.0)]))
    both = CognitionNode._prior_from_samples(np.array([1.5, 1.0]), *node._prior_samples)
    assert both.nx == pytest.approx(-0.3, abs=1e-3)
    assert both.confidence > left.confidence and both.confidence == pytest.approx(2 / 3, abs=0.03)


def test_the_switch_reads_the_prior_from_the_samples_and_the_default_from_the_association() -> None:
    first = CognitionNode(CognitionConfig(), seed=1)
    _drive(first, (-0.4, 0.5), 0.0, 10.0)
    here = np.array([1.1, 1.0])
    plain = CognitionNode(CognitionConfig(), seed=1, platform=first.platform)
    plain.step(0.0, here, np.array([0.0, 0.5]))
    assert plain._prior_samples is None  # the node alone (no assembly): the association
    assert plain._prior_at(here) == plain._prior.predict(here, activity=False)
    node = CognitionNode(CognitionConfig(), seed=1, platform=first.platform, prior_from_samples=True)
    node.step(0.0, here, np.array([0.0, 0.5]))
    p = node._prior_at(here)
    assert p.nx == pytest.approx(-0.4, abs=0.01) and p.ny == pytest.approx(0.5, abs=0.01)
    # the first session crept over only 0.2 m of the 0.3 m-wide place field: a part of one pass (n ~ 0.25)
    assert 0.1 < p.confidence < 0.35
    node.new_map_frame(1.0, "test")  # the samples' places are in the old frame
    assert node._prior_at(here).confidence == 0.0


def test_the_assembly_passes_the_switch_to_the_cognition_node() -> None:
    from pacavatar.act.sensitivity import SensitivityConfig
    from pacavatar.config import SystemConfig
    from pacavatar.nodes.assembly import make_cognition

    assert SensitivityConfig().prior_from_samples is True  # the default, as measured on seeds 5..9
    assert make_cognition(SystemConfig()).prior_from_samples is True
    off = SystemConfig(sensitivity=SensitivityConfig(prior_from_samples=False))
    assert make_cognition(off).prior_from_samples is False
    node = make_cognition(SystemConfig())
    assert node.prior_effective is True and node.prior_agreement is False  # the defaults, as measured on seeds 5..9
    both = make_cognition(SystemConfig(sensitivity=SensitivityConfig(prior_agreement=True)))
    assert both.prior_effective is True and both.prior_agreement is True
    old = SystemConfig(sensitivity=SensitivityConfig(prior_effective=False, prior_agreement=False))
    node = make_cognition(old)
    assert node.prior_effective is False and node.prior_agreement is False


def test_the_operator_side_wires_the_feedforward_into_the_cognition_node() -> None:
    from pacavatar.clock import SimClock
    from pacavatar.config import SystemConfig
    from pacavatar.nodes.assembly import build_operator

    side = build_operator(SystemConfig(), SimClock(), lambda topic, msg: None)
    assert side.cognition._feedforward is side.node.sensitivity


def _two_sessions(first_nx: float, second_nx: float) -> np.ndarray:
    """Two sessions over the same 3 m (the second starts back at x = 0: the jump between them)."""
    return np.concatenate([_samples(first_nx, 0.0, 3.0), _samples(second_nx, 0.0, 3.0)])


def test_the_agreement_of_the_sessions_sets_the_prior_s_confidence() -> None:
    """``prior_agreement``: the shrinkage m^2 / (m^2 + SE^2) with the pass-to-pass variance measured
    between the sessions; one session keeps n / (n + 1)."""
    node = CognitionNode(CognitionConfig(), seed=1, prior_from_samples=True, prior_agreement=True)
    here = np.array([1.5, 1.0])
    node._take_prior_samples(_samples(-0.2, 0.0, 3.0))
    assert node._prior_samples is not None and node._prior_samples[3] is None  # one session: the count rule
    one = CognitionNode._prior_from_samples(here, *node._prior_samples)
    assert one.confidence == pytest.approx(0.5, abs=0.02)
    node._take_prior_samples(_two_sessions(-0.2, -0.2))
    agree = CognitionNode._prior_from_samples(here, *node._prior_samples)
    # var = m^2 / k with k = 2 sessions, SE^2 = var / n with n = 2 passes: m^2 / (m^2 + m^2 / 4) = 0.8
    assert agree.nx == pytest.approx(-0.2, abs=1e-3) and agree.confidence == pytest.approx(0.8, abs=0.02)
    node._take_prior_samples(_two_sessions(-0.3, -0.1))
    differ = CognitionNode._prior_from_samples(here, *node._prior_samples)
    # s^2 = 0.01, var = (0.04 + 2 * 0.01) / 2 = 0.03, SE^2 = 0.015: 0.04 / 0.055
    assert differ.nx == pytest.approx(-0.2, abs=1e-3) and differ.confidence == pytest.approx(0.04 / 0.055, abs=0.02)
    node._take_prior_samples(_two_sessions(-0.3, 0.3))
    opposite = CognitionNode._prior_from_samples(here, *node._prior_samples)
    assert opposite.confidence < 0.01  # the sessions cancel: nothing to feed forward
    count = CognitionNode(CognitionConfig(), seed=1, prior_from_samples=True)  # the switch off
    count._take_prior_samples(_two_sessions(-0.3, -0.1))
    assert CognitionNode._prior_from_samples(here, *count._prior_samples).confidence == pytest.approx(2 / 3, abs=0.03)


class _Fed:
    fed_forward_nx = 0.0


def test_the_prior_adds_back_what_was_fed_forward_with_each_sample() -> None:
    """``prior_effective``: each (place, lean) sample keeps the turn lean (b) fed forward with it
    (saved in the node's state), and the prior reads the lean plus it: the steering the place took."""
    first = CognitionNode(CognitionConfig(), seed=1)
    src = _Fed()
    src.fed_forward_nx = -0.1
    first.follow_feedforward(src)
    _drive(first, (-0.3, 0.5), 0.0, 10.0)
    n = len(first.platform.association_samples)
    assert n > 50 and list(first._fed) == [-0.1] * n  # one value per sample
    state = first.state_dict()
    here = np.array([1.1, 1.0])
    for effective, want in ((True, -0.4), (False, -0.3)):
        node = CognitionNode(CognitionConfig(), seed=1, platform=first.platform, prior_from_samples=True,
                             prior_effective=effective)  # fmt: skip
        node.load_state_dict(state)
        node.step(0.0, here, np.array([0.0, 0.5]))
        assert node._prior_at(here).nx == pytest.approx(want, abs=0.01)
    bad = CognitionNode(CognitionConfig(), seed=1)
    bad.load_state_dict({"fed_forward_nx": [0.1, "x"]})
    assert not bad._fed  # not a list of numbers: dropped
    bad.load_state_dict({"fed_forward_nx": [0.1, 0.2]})
    assert list(bad._fed) == [0.1, 0.2]
    bad.new_map_frame(1.0, "test")
    assert not bad._fed  # (with the platform's samples)
