"""Live relocalisation: the operator's saved SLAM map goes to the robot, which finds itself in it.

``pacavatar operator --model DIR`` holds the SLAM map of earlier sessions
(``nodes/model_store.py``). The lockstep session puts it into the robot's SLAM before the first
scan (``RelocalisingSlam``); the live robot is another program, started before the operator, so:

* **The operator** (:class:`PriorSender`) publishes the map once the robot is alive on the link
  and the operator holds its control lease, as one ``msgs.SlamPrior`` on ``keys.SLAM_PRIOR``
  stamped in the robot's clock with the operator's lease claim (the log-odds zlib-compressed: a
  room is a few kB; a map whose frame exceeds the topic's payload limit is not sent, and an event
  says so). It sends it again every ``resend_s`` until the robot's status names its ``map_id``,
  because a subscriber declared after the publication hears nothing of it. Until the robot's status says
  how relocalisation went, the operator's cognition does not learn from the robot's SLAM map and
  pose (``holds``): those are in a provisional frame that is about to be replaced.
* **The robot** takes a map only from the lease holder (``ControlLease.admit_prior``, in
  ``nodes/live/robot.py``; anyone else's is refused, logged and counted like a command, and the
  robot goes on). :class:`LiveRelocaliser` decodes and checks the map, keeps the next
  ``RelocaliseConfig.scans`` scans with their odometry (``scan``, the robot node's hook), and
  runs the global search (``relocalise.relocalise_from_scans``) on a worker thread, off the
  control loop, whose heavy kernel releases the GIL. The loop picks the outcome up (``poll``):
  localised, the robot's SLAM becomes a new ``Slam`` continuing the saved map from the pose found
  (the frame of the operator's perceptual GNG); not localised, the SLAM the robot was running
  goes on. ``slam.relocalised`` / ``slam.relocalisation_failed`` events say which, and the
  status's ``relocalisation`` block carries the map id and the state.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from pacavatar import msgs
from pacavatar.bus import codec, keys
from pacavatar.msgs import Event, EventKind
from pacavatar.perceive.slam.mapfile import SavedMap
from pacavatar.perceive.slam.relocalise import (
    GlobalLocaliser,
    Relocalisation,
    RelocaliseConfig,
    relocalisation_event,
    relocalise_from_scans,
)

__all__ = ["LiveRelocaliser", "PriorSender", "RobotMap"]

log = logging.getLogger(__name__)

Publish = Callable[[str, Any], None]

# the robot's relocalisation states (its status's ``relocalisation.state``)
IDLE, COLLECTING, SEARCHING, RELOCALISED, FAILED = "idle", "collecting", "searching", "relocalised", "failed"
DONE = (RELOCALISED, FAILED)
MAX_LIVE_CELLS = 16_000_000  # a map sent to the robot larger than this (200 m x 200 m at 5 cm) is refused


class LiveRelocaliser:
    """The robot side: ``offer`` a received ``SlamPrior`` (loop thread), ``scan`` every scan with
    its odometry (the robot node's ``scan_hook``), ``poll`` once per loop to take the worker's
    outcome into the robot node, ``status()`` for the robot's status. Everything that grows with
    the map (decoding it, the search pyramid, the search, the continuing SLAM) runs on the worker;
    the loop only keeps ``config.scans`` scans' points."""

    def __init__(
        self, publish: Publish, config: RelocaliseConfig | None = None, max_cells: int = MAX_LIVE_CELLS
    ) -> None:
        self.publish = publish
        self.config = config or RelocaliseConfig()
        self.max_cells = max_cells
        self.state = IDLE
        self.map_id = ""
        self.result: Relocalisation | None = None
        self.counters = {"priors_rx": 0, "priors_refused": 0}
        self._points: Callable[[msgs.LaserScan], tuple[np.ndarray, np.ndarray]] | None = None
        self._kept: list[tuple[msgs.Odometry, np.ndarray]] = []
        self._scans = threading.Event()  # the kept scans are complete: the worker may search
        self._t_s = math.nan
        self._thread: threading.Thread | None = None
        self._outcome: tuple[Relocalisation, Any] | None = None
        self._error = ""
        self._closing = False

    # -- the loop thread -----------------------------------------------------------------------
    def offer(self, msg: Any, now: float, node: Any) -> None:
        """A message on ``keys.SLAM_PRIOR``: start relocalising in it (a repeat of the map in hand,
        or any map once one is being or has been used, is ignored)."""
        if not isinstance(msg, msgs.SlamPrior):
            self.counters["priors_refused"] += 1
            return
        if msg.map_id == self.map_id or self.state in (COLLECTING, SEARCHING, RELOCALISED):
            return
        self.counters["priors_rx"] += 1
        self.map_id = msg.map_id
        slam = getattr(node, "slam", None)
        if slam is None:
            self._fail(now, "the robot runs no SLAM (start it with --slam)")
            return
        self._points = slam._scan_points  # noqa: SLF001 - the SLAM's own reading of a scan
        self._kept, self._t_s, self._outcome, self._error = [], now, None, ""
        self._scans.clear()
        self.state = COLLECTING
        self._thread = threading.Thread(target=self._work, args=(msg, slam.config), name="relocalise", daemon=True)
        self._thread.start()
        log.info("relocalising in the operator's saved map %s (%d x %d cells)", msg.map_id, msg.width, msg.height)

    def scan(self, scan: msgs.LaserScan, odom: msgs.Odometry) -> None:
        """One scan with the odometry at it (the robot node's hook): kept until ``config.scans``."""
        if self.state != COLLECTING or self._points is None or self._scans.is_set():
            return
        pts, hit = self._points(scan)
        self._kept.append((odom, pts[hit]))
        if len(self._kept) >= self.config.scans:
            self._t_s = scan.t_s
            self._scans.set()

    def poll(self, node: Any) -> None:
        """Take a finished worker's outcome into the robot node (its SLAM and motion filter) and
        say so."""
        if self.state not in (COLLECTING, SEARCHING) or (self._thread is not None and self._thread.is_alive()):
            if self.state == COLLECTING and self._scans.is_set():
                self.state = SEARCHING
            return
        self._thread = None
        if self._outcome is None:
            self._fail(self._t_s, self._error or "the search did not finish")
            return
        r, slam = self._outcome
        self._outcome = None
        self.result = r
        if r.ok:
            node.slam = slam
            node.slam_gate.reset()  # the next scan is matched in the saved map's frame
            self.state = RELOCALISED
            self.publish(keys.EVENTS, relocalisation_event(self._t_s, r, source="robot"))
        else:
            self.state = FAILED
            ev = relocalisation_event(self._t_s, r, source="robot")
            detail = f"not localised in the saved map ({r.reason}); the robot's own map goes on"
            self.publish(keys.EVENTS, Event(t_s=ev.t_s, kind=ev.kind, detail=detail, source="robot", data=ev.data))

    def status(self) -> dict[str, Any]:
        r = self.result
        out: dict[str, Any] = {"state": self.state, "map_id": self.map_id, **self.counters}
        if r is not None:
            out.update(score=r.score if math.isfinite(r.score) else None, cpu_s=r.cpu_s, reason=r.reason)
            if r.ok:
                out.update(x_m=float(r.pose[0]), y_m=float(r.pose[1]), theta_rad=float(r.pose[2]))
        return out

    def close(self) -> None:
        self._closing = True
        self._scans.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def _fail(self, t_s: float, reason: str) -> None:
        self.state = FAILED
        self.publish(
            keys.EVENTS,
            Event(
                t_s=t_s,
                kind=EventKind.SLAM_RELOCALISATION_FAILED,
                source="robot",
                detail=f"not relocalised: {reason}",
                data={"reason": reason, "map_id": self.map_id},
            ),
        )

    # -- the worker thread -----------------------------------------------------------------------
    def _work(self, msg: msgs.SlamPrior, slam_config: Any) -> None:
        """Decode the map and build its search pyramid while the scans come in, then search."""
        try:
            saved = SavedMap.from_prior(msg, self.max_cells)
        except ValueError as exc:
            self.counters["priors_refused"] += 1
            self._error = f"the saved map does not decode: {exc}"
            return
        try:
            localiser = GlobalLocaliser(saved, self.config)
            self._scans.wait()
            if self._closing:
                return
            self._outcome = relocalise_from_scans(saved, self._kept, slam_config, self.config, localiser)
        except Exception as exc:  # a failed search must not take the robot down: it is reported
            log.exception("relocalisation failed")
            self._error = f"the search failed: {type(exc).__name__}: {exc}"


class PriorSender:
    """The operator side: ``step`` once per loop publishes the saved map while it may (the robot
    alive, the lease held) and the robot has not acknowledged it; ``holds(topic)`` says whether
    the cognition should not hear the robot's SLAM ``topic`` yet. ``claim``: the operator's lease
    claim, which every copy carries."""

    def __init__(self, saved: SavedMap, limit_bytes: int, resend_s: float = 2.0, claim: str = "") -> None:
        self.saved = saved
        self.map_id = saved.digest()
        self.limit_bytes = limit_bytes
        self.resend_s = resend_s
        self.claim = claim
        self.sent = 0
        self.outcome = ""  # the robot's relocalisation state for this map once done, or "too large"
        self._next_s = -math.inf
        self._msg: msgs.SlamPrior | None = None
        self._frame: bytes | None = None

    def holds(self, topic: str) -> bool:
        return not self.outcome and topic in (keys.SLAM_MAP, keys.SLAM_POSE)

    def step(
        self,
        now: float,
        may_send: bool,
        robot_status: dict[str, Any],
        publish: Publish,
        robot_t_s: float | None = None,
    ) -> None:
        """``publish(topic, msg)`` sends on the bus and records (the runner's ``_publish``);
        ``may_send``: the robot is alive and this operator holds the lease; ``robot_t_s``: the
        robot's clock now (each copy is stamped with it; None: ``now``)."""
        if self.outcome:
            return
        reloc = robot_status.get("relocalisation")
        if isinstance(reloc, dict) and reloc.get("map_id") == self.map_id:
            state = reloc.get("state")
            if state in DONE:
                self.outcome = str(state)
                return
            if state in (COLLECTING, SEARCHING):
                return  # the robot has it: no more copies
        if not may_send or now < self._next_s:
            return
        t = now if robot_t_s is None else robot_t_s
        if self._msg is None or self._frame is None:  # compressed and framed once
            self._msg = replace(self.saved.to_prior(t), claim=self.claim)
            self._frame = codec.encode(keys.SLAM_PRIOR, self._msg)
        msg = replace(self._msg, t_s=t)  # stamped afresh: the robot refuses a stale copy
        if len(self._frame) > self.limit_bytes:
            self.outcome = "too large"
            h, w = self.saved.shape
            publish(
                keys.EVENTS,
                Event(
                    t_s=now,
                    kind=EventKind.SLAM_RELOCALISATION_FAILED,
                    source="operator",
                    detail=f"the saved map ({w} x {h} cells, {len(self._frame)} bytes on the wire) "
                    f"exceeds the link's {self.limit_bytes}-byte limit: not sent",
                    data={"map_id": self.map_id, "bytes": len(self._frame)},
                ),
            )
            return
        publish(keys.SLAM_PRIOR, msg)
        if self.sent == 0:
            h, w = self.saved.shape
            publish(
                keys.EVENTS,
                Event(
                    t_s=now,
                    kind=EventKind.SLAM_PRIOR_SENT,
                    source="operator",
                    detail=f"the saved map {self.map_id} ({w} x {h} cells, {len(self._frame)} bytes) to the robot",
                    data={"map_id": self.map_id, "bytes": len(self._frame)},
                ),
            )
        self.sent += 1
        self._next_s = now + self.resend_s


class RobotMap:
    """The operator side's copy of the robot's live SLAM map, for the model folder at the end.

    The robot publishes its map on ``slam/map`` (every ``RobotNode.map_period_s``) and its pose on
    ``slam/pose``; the operator keeps the latest map (``on_map``) and where the robot went, a node
    every ``node_spacing_m`` (``on_pose``: the loop-closure search of the next session's
    ``Slam.continue_map`` looks for the old map from there). Only what the cognition hears goes
    in (``PriorSender.holds``: not the provisional frame before the relocalisation's outcome).
    ``continues(node_xy)``: the robot was localised in the saved map, so its map continues that
    one and the saved trajectory is in the same frame. ``saved_map()``: the map to save (log-odds
    from the grid's percentages: ``SavedMap.from_occupancy``), None before any map arrived."""

    def __init__(self, node_spacing_m: float = 0.25) -> None:
        self.node_spacing_m = node_spacing_m
        self.latest: msgs.SlamMap | None = None
        self.maps = 0
        self._base_xy = np.zeros((0, 2))
        self._xy: list[tuple[float, float]] = []

    def on_map(self, msg: Any) -> None:
        if isinstance(msg, msgs.SlamMap):
            self.latest = msg
            self.maps += 1

    def on_pose(self, msg: Any) -> None:
        if not isinstance(msg, msgs.Pose2D) or not (math.isfinite(msg.x_m) and math.isfinite(msg.y_m)):
            return
        if self._xy:
            x, y = self._xy[-1]
            if math.hypot(msg.x_m - x, msg.y_m - y) < self.node_spacing_m:
                return
        self._xy.append((float(msg.x_m), float(msg.y_m)))

    @property
    def nodes(self) -> int:
        """Trajectory nodes of this robot program's frame so far."""
        return len(self._xy)

    def continues(self, node_xy: np.ndarray) -> None:
        self._base_xy = np.asarray(node_xy, dtype=np.float64).reshape(-1, 2)

    def saved_map(self) -> SavedMap | None:
        if self.latest is None:
            return None
        xy = np.concatenate([self._base_xy, np.array(self._xy, dtype=np.float64).reshape(-1, 2)])
        return SavedMap.from_occupancy(self.latest.grid, xy)
