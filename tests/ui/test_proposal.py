"""Two-step gaze waypoints (ui/proposal.py): the floor proposes, GO confirms; expiry, cancel."""

import pytest

from pacavatar.ui.dwell import Rect
from pacavatar.ui.proposal import CONFIRM, FLOOR, ProposalConfig, WaypointSelection

CAM = Rect(0.0, 0.0, 0.5, 0.8)


def sel(**kw) -> WaypointSelection:
    return WaypointSelection(CAM, ProposalConfig(**kw))


def test_a_floor_dwell_only_proposes_and_go_confirms_it():
    s = sel()
    assert not s.confirm_live(0.0)
    assert s.activate(FLOOR, 1.0, 0.25, 0.6) is None  # no waypoint yet
    p = s.pending(1.5)
    assert p is not None and (p.u, p.v) == pytest.approx((0.5, 0.75))
    assert s.confirm_live(1.5)
    assert s.activate(CONFIRM, 3.0, 0.1, 0.9) == pytest.approx((0.5, 0.75))  # GO: the proposal's point
    assert s.pending(3.0) is None and not s.confirm_live(3.0)
    assert s.activate(CONFIRM, 3.5, 0.1, 0.9) is None  # confirmed once only
    assert (s.proposed, s.confirmed) == (1, 1)


def test_a_proposal_expires_without_confirmation():
    s = sel(expire_ms=4000.0)
    s.activate(FLOOR, 10.0, 0.25, 0.6)
    assert s.pending(13.99) is not None
    assert s.snapshot(12.0)["proposal"]["left_s"] == pytest.approx(2.0)
    assert s.activate(CONFIRM, 14.0, 0.1, 0.9) is None  # too late: nothing is sent
    assert (s.expired, s.confirmed) == (1, 0)
    assert s.snapshot(14.0)["proposal"] is None


def test_another_target_or_cancel_clears_and_a_new_floor_dwell_replaces():
    s = sel()
    s.activate(FLOOR, 0.0, 0.25, 0.6)
    assert s.activate("clutch", 1.0, 0.5, 0.9) is None
    assert s.pending(1.0) is None and s.cancelled == 1
    assert s.activate(CONFIRM, 2.0, 0.1, 0.9) is None
    s.activate(FLOOR, 3.0, 0.25, 0.6)
    s.activate(FLOOR, 5.0, 0.1, 0.4)  # looked elsewhere on the floor: the marker moves
    assert s.replaced == 1 and s.activate(CONFIRM, 6.0, 0.1, 0.9) == pytest.approx((0.2, 0.5))
    s.activate(FLOOR, 7.0, 0.25, 0.6)
    assert s.cancel(7.5) is True and s.cancel(7.6) is False  # STOP
    assert s.activate(FLOOR, 8.0, 0.9, 0.6) is None and s.pending(8.0) is None  # off the camera view
    assert s.confirmed == 1


def test_single_dwell_peer_sends_at_once_and_go_means_nothing():
    s = sel(two_step=False)
    assert s.activate(FLOOR, 0.0, 0.25, 0.6) == pytest.approx((0.5, 0.75))
    assert not s.confirm_live(0.1) and s.activate(CONFIRM, 0.5, 0.1, 0.9) is None
    assert (s.proposed, s.confirmed) == (0, 1)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "6000"])
def test_bad_expiry_is_refused(bad):
    with pytest.raises(ValueError, match="expire_ms"):
        ProposalConfig(expire_ms=bad)
