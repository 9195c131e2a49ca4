"""Gaze waypoints in two steps: a dwell on the floor *proposes* a target, a dwell on GO confirms it.

In waypoint mode the floor of the camera view is where a driving patient looks all the time, so a
floor dwell alone cannot mean "go there": fixation identification, however strict, does not tell
intent from looking (the "Midas touch" of gaze interaction, Jacob 1990): natural viewing of the
floor ahead is made of real, long, steady fixations. ``bench/bench_dwell.py`` (12 x 10 min of
simulated natural viewing): a single floor dwell set 92 waypoints per 10 minutes; a four times
stricter dispersion threshold (I-DT style, ~0.4 deg) brought that to 0.25 only by refusing the
deliberate fixations too (fixational drift and tracker noise exceed it: 0 of 12 deliberate
waypoints in 20 s). The robot must move only on a selection that natural viewing does not make,
so the floor dwell only proposes (the same bench: 0 confirmed per 10 minutes, 11 of 12 deliberate
waypoints, median 5.8 s from the first look to GO's confirmation, against 3.0 s single-dwell):

* a floor dwell (lock-on and dwell as every target, ``ui/dwell.py``) *proposes* the point: a
  marker on the camera view, and GO appears in the button row (in NEXT's place: NEXT is live only
  while calibrating, GO only after), away from the floor, where a driving patient does not look;
* a dwell on GO (lock-on and dwell again, after the refractory time of the floor's activation)
  *confirms* it: only then is the waypoint sent (``DisplayHub.connect_requests(on_waypoint=)``);
* the proposal expires after ``expire_ms`` (a few seconds) without confirmation; a new floor
  dwell elsewhere replaces it (moves the marker); a dwell on any other target (STOP, the clutch,
  the mode...), a look-away stop or STOP clears it.

``two_step=False`` is the old single-dwell floor (a floor dwell is a waypoint), kept as the peer
of the benchmark. Pure and clock-driven, like ``ui/dwell.py``: the hub and the benchmark run the
same object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pacavatar.ui.dwell import Rect, display_to_camera

__all__ = ["CONFIRM", "FLOOR", "Proposal", "ProposalConfig", "WaypointSelection"]

FLOOR = "floor"
"""The layout's point target on the camera view's floor (proposes)."""
CONFIRM = "go"
"""The layout's GO target (confirms the proposal)."""


@dataclass(frozen=True, slots=True)
class ProposalConfig:
    two_step: bool = True  # a floor dwell proposes, GO confirms (False: a floor dwell is a waypoint)
    expire_ms: float = 6000.0  # not confirmed within this: dropped (GO takes >= 2.25 s: refractory, lock-on, dwell)

    def __post_init__(self) -> None:
        v = self.expire_ms
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"proposal.expire_ms must be a finite number > 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class Proposal:
    """A proposed waypoint: camera image ``u, v`` (0..1, top-left), display ``x, y``, when."""

    u: float
    v: float
    x: float
    y: float
    t_s: float
    expires_s: float

    def to_dict(self, now_s: float) -> dict[str, float]:
        return {
            "u": self.u,
            "v": self.v,
            "t_s": self.t_s,
            "expires_s": self.expires_s,
            "left_s": max(0.0, self.expires_s - now_s),
        }


class WaypointSelection:
    """The floor's proposal and its confirmation; ``activate`` says when a waypoint is sent."""

    def __init__(self, camera: Rect, config: ProposalConfig | None = None) -> None:
        self.camera = camera
        self.config = config or ProposalConfig()
        self._pending: Proposal | None = None
        self.proposed = 0
        self.confirmed = 0  # waypoints sent (single-dwell: every floor activation)
        self.expired = 0
        self.cancelled = 0
        self.replaced = 0

    def pending(self, t_s: float) -> Proposal | None:
        """The live proposal at ``t_s`` (one past its time is dropped and counted as expired)."""
        p = self._pending
        if p is not None and t_s >= p.expires_s:
            self._pending = None
            self.expired += 1
            return None
        return p

    def confirm_live(self, t_s: float) -> bool:
        """Whether GO means something now (a proposal is pending)."""
        return self.config.two_step and self.pending(t_s) is not None

    def activate(self, name: str, t_s: float, x: float, y: float) -> tuple[float, float] | None:
        """A target activated (dwell or click) at display point ``x, y``: the waypoint ``(u, v)``
        to send now, or None. A floor activation proposes (or, single-dwell, is the waypoint); GO
        confirms the live proposal; any other target clears it."""
        if name == FLOOR:
            uv = display_to_camera(x, y, self.camera)
            if uv is None:
                return None
            if not self.config.two_step:
                self.confirmed += 1
                return uv
            if self.pending(t_s) is not None:
                self.replaced += 1
            self.proposed += 1
            self._pending = Proposal(uv[0], uv[1], x, y, t_s, t_s + self.config.expire_ms * 1e-3)
            return None
        if name == CONFIRM:
            p = self.pending(t_s)
            if p is None:
                return None
            self._pending = None
            self.confirmed += 1
            return p.u, p.v
        self.cancel(t_s)
        return None

    def cancel(self, t_s: float) -> bool:
        """Clear the live proposal (STOP, another target); True if there was one."""
        if self.pending(t_s) is None:
            return False
        self._pending = None
        self.cancelled += 1
        return True

    def snapshot(self, t_s: float) -> dict[str, Any]:
        p = self.pending(t_s)
        return {
            "two_step": self.config.two_step,
            "proposal": None if p is None else p.to_dict(t_s),
            "expire_ms": self.config.expire_ms,
            "counts": {
                "proposed": self.proposed,
                "confirmed": self.confirmed,
                "expired": self.expired,
                "cancelled": self.cancelled,
                "replaced": self.replaced,
            },
        }
