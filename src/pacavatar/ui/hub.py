"""The display hub: what the operator's display shows, and what the page asks for.

``DisplayHub`` sits between the bus and the web server (``ui/server.py``). It is a bus subscriber
(``on_message(topic, msg)``, subscribe it with ``bus.subscribe_all(hub.on_message)``) that keeps
only the *latest* of each thing the page draws:

* the camera JPEG (``camera/image``), with its sequence number so a server sends each frame once;
* the operator's centre of gravity (``operator/cog``) as a lean normalised by the calibrated range
  of motion (``OperatorCalibration.normalise``, before the dead zone) and the dead zone, so the page
  draws the dot and the square inside which a lean counts as no lean (``apply_dead_zone`` works per
  axis, hence a square);
* the belt's 8 intensities (``belt/pattern``), the robot's speed (``base/odom``), the base's sensor
  state and battery (``base/state``);
* the robot's safety state, followed from the safety layer's events (``safety.armed``,
  ``safety.stop`` with its reason, ``safety.bump_stop`` / ``safety.bump_released``) and the base
  state's cliff and wheel-drop flags, unless a live runner sets it with ``set_safety``;
* the calibration phase (``operator.phase`` events, or ``begin_phase``) with its instruction text
  and progress, the recent events, the latest gaze point (``operator/gaze``);
* the link state and round-trip latency, which only a live runner knows (``set_link``).

Requests from the page go the other way through callbacks: ``request_arm``, ``request_stop`` and
``push_gaze`` call the ``on_arm``, ``on_stop`` and ``on_gaze`` callables given to the constructor
or to ``connect_requests``. The callbacks run on the server's thread: hand the request to the
thread that owns the bus (a queue, ``MouseGaze.push``, the live operator's ``request_arm``), do not
publish from them. A callback that raises is logged and counted, and the request reports failure.

Dwell targets (``ui/dwell.py``): the hub's layout (``DisplayHubConfig.layout``, ``default_layout``)
puts the camera view and large targets (NEXT, ARM, the rest/drive clutch, the lean/waypoint mode,
STOP, and in waypoint mode the camera view's floor) on the display, in the gaze's coordinates
(normalised to the whole display). Each ``operator/gaze`` sample, and the time the other messages
carry, advance a ``DwellMachine``; an activation calls the same requests as a click
(``request_target``): ``on_arm``, ``on_stop``, ``on_next``, ``on_clutch``, ``on_mode``,
``on_waypoint`` (camera image coordinates, ``display_to_camera``; in two steps: a floor dwell
proposes, a dwell on GO confirms and only then calls it, ``ui/proposal.py``), and queues an ``Event``
(``ui.dwell``, ``ui.click``, ``ui.look_away``) that the runner publishes from its own thread
(``take_events``). ``status()["dwell"]`` has the layout, each target's fill, the locked target,
gaze loss, the clutch and the mode. ``gaze_operates=False`` for a gaze that is not the patient's
looking at this display (a simulated patient's gaze on the camera image).

Mounting it (a live operator program, or ``nodes/watch.py`` for a simulated session)::

    hub = DisplayHub()
    bus.subscribe_all(hub.on_message)
    hub.connect_requests(on_arm=lambda source: operator.request_arm(),
                         on_stop=lambda reason: inbox.put(("disarm", reason)),
                         on_gaze=mouse_gaze.push)
    server = ServerThread(create_app(hub), "127.0.0.1", 8080).start()   # ui/server.py
    # at the status rate: hub.set_link("connected", rtt_ms); hub.set_safety(armed, reason, ...)

Thread-safety: every method may be called from any thread; one lock guards the state and
``status()`` returns a fresh JSON-ready snapshot. Times: ``t_s`` fields are on the session clock
(the messages' own stamps); the hub's notion of "now" is the newest stamp it has seen, so phase
progress and gaze freshness work the same on a simulated and on a wall clock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.msgs import (
    BaseMode,
    BaseState,
    BeltPattern,
    CameraFrame,
    CenterOfGravity,
    Event,
    EventKind,
    GazeSample,
    Odometry,
    OperatorCalibration,
    Phase,
)
from pacavatar.ui.dwell import LOOK_AWAY, Activation, DwellConfig, DwellMachine, DwellTarget, Rect, display_to_camera
from pacavatar.ui.mapview import MAP_TOPICS, MapState
from pacavatar.ui.proposal import CONFIRM, FLOOR, ProposalConfig, WaypointSelection

__all__ = ["DisplayHub", "DisplayHubConfig", "DisplayLayout", "PHASE_INSTRUCTIONS", "PHASE_ORDER", "default_layout"]

log = logging.getLogger(__name__)

PHASE_ORDER = Phase.CALIBRATION
"""The calibration phases in the order the operator goes through them (``nodes/operator.py``)."""

PHASE_INSTRUCTIONS: dict[str, tuple[str, str]] = {
    # phase: (the big words, a smaller line under them)
    "empty": ("Please wait", "Checking the empty mattress"),
    "neutral": ("Sit relaxed", "Sit still in your usual position"),
    "forward": ("Lean forward", "as far as is comfortable"),
    "back": ("Lean back", "as far as is comfortable"),
    "left": ("Lean to your left", "as far as is comfortable"),
    "right": ("Lean to your right", "as far as is comfortable"),
    "drive": ("Ready to drive", "Lean the way you want to go"),
}
"""What the page says in each phase (``drive`` is shown briefly when driving begins)."""

OnArm = Callable[[str], Any]
OnStop = Callable[[str], Any]
OnGaze = Callable[[float, float], Any]
OnNext = Callable[[str], Any]
OnClutch = Callable[[bool], Any]
OnMode = Callable[[str], Any]
OnWaypoint = Callable[[float, float], Any]

MODES = ("lean", "waypoint")
"""The drive modes: leaning (equation (1)) or gaze waypoints on the camera view's floor."""


# -- the display layout: dwell targets and the camera view (ui/dwell.py) -------------------------
@dataclass(frozen=True, slots=True)
class DisplayLayout:
    """Where things are on the display, normalised to the whole page (gaze's coordinates): the
    camera view and the dwell targets. The page draws them from ``status()["dwell"]["layout"]``."""

    camera: Rect
    targets: tuple[DwellTarget, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "camera": self.camera.to_dict(),
            "targets": [
                {"name": t.name, "label": t.label, "rect": t.rect.to_dict(), "point": t.point} for t in self.targets
            ],
        }


def default_layout() -> DisplayLayout:
    """A 16:9 display: the camera view (4:3) top left, the status column to its right, and a row
    of five large targets along the bottom (each about 100 x 50 mm on a 24-inch display, far larger
    than the eye tracker's error): NEXT, ARM, the rest/drive clutch, the mode switch, STOP (at the
    right end, red). In waypoint mode the camera view's floor (its lower 55 %) is a point target; a
    floor dwell proposes a waypoint, confirmed by GO, which takes NEXT's place (NEXT is live only
    while calibrating, GO only with a proposal after it: ``ui/proposal.py``)."""
    cam = Rect(0.01, 0.015, 0.585, 0.78)  # 0.585 * 16 / (0.78 * 9) = 4 / 3
    y, h, gap = 0.815, 0.17, 0.01
    w = (0.98 - 4 * gap) / 5
    names = (("next", "NEXT"), ("arm", "ARM"), ("clutch", "REST"), ("mode", "WAYPOINTS"), ("stop", "STOP"))
    targets = [DwellTarget(n, Rect(0.01 + k * (w + gap), y, w, h), label) for k, (n, label) in enumerate(names)]
    go = DwellTarget(CONFIRM, targets[0].rect, "GO")
    floor = DwellTarget(FLOOR, Rect(cam.x, cam.y + 0.45 * cam.h, cam.w, 0.55 * cam.h), "", point=True)
    return DisplayLayout(camera=cam, targets=(*targets, go, floor))


# -- end of the display layout -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DisplayHubConfig:
    max_events: int = 12  # recent events kept for the page
    uncalibrated_range_m: float = 0.08  # lean shown at full scale before the calibration is known
    default_dead_zone: float = 0.08  # drawn until the calibration's own is known (OperatorCalibration)
    gaze_fresh_ms: float = 500.0  # a gaze point older than this is not drawn
    link_stale_ms: float = 2000.0  # "connected" with no set_link for this long is shown as lost
    drive_banner_s: float = 3.0  # how long "Ready to drive" stays after the calibration
    fps_window_frames: int = 30  # camera frames over which the frame rate is measured
    phase_durations_s: tuple[tuple[str, float], ...] = ()  # (phase, seconds) when the runner knows them
    gaze_operates: bool = True  # gaze samples dwell on the targets (False: a gaze that is not the patient's)
    dwell: DwellConfig = field(default_factory=DwellConfig)
    layout: DisplayLayout = field(default_factory=default_layout)
    proposal: ProposalConfig = field(default_factory=ProposalConfig)  # the floor proposes, GO confirms

    def __post_init__(self) -> None:
        names = {t.name for t in self.layout.targets}
        if self.proposal.two_step and FLOOR in names and CONFIRM not in names:
            raise ValueError(f"a layout with a {FLOOR!r} target needs a {CONFIRM!r} target to confirm its proposals")
        if self.max_events < 1:
            raise ValueError(f"max_events must be >= 1, got {self.max_events}")
        if not self.uncalibrated_range_m > 0:
            raise ValueError(f"uncalibrated_range_m must be > 0, got {self.uncalibrated_range_m}")
        if self.fps_window_frames < 2:
            raise ValueError(f"fps_window_frames must be >= 2, got {self.fps_window_frames}")


def _finite_or_none(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _clean(o: Any) -> Any:
    """Non-finite floats -> None (JSON has no NaN), recursively; numpy scalars -> Python."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


class DisplayHub:
    """Latest state for the display, fed from the bus; requests from the page via callbacks."""

    def __init__(
        self,
        config: DisplayHubConfig | None = None,
        on_arm: OnArm | None = None,
        on_stop: OnStop | None = None,
        on_gaze: OnGaze | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or DisplayHubConfig()
        self._wall = wall
        self._lock = threading.Lock()
        self._on_arm = on_arm
        self._on_stop = on_stop
        self._on_gaze = on_gaze
        self._durations = dict(self.config.phase_durations_s)
        self._now_s = 0.0
        # camera
        self._jpeg: bytes | None = None
        self._frame_seq = 0  # counts frames this hub received (not the camera's own seq)
        self._frame_meta: dict[str, Any] | None = None
        self._frame_times: deque[float] = deque(maxlen=self.config.fps_window_frames)
        self._frames_without_jpeg = 0
        # operator
        self._cog: CenterOfGravity | None = None
        self._calibration: OperatorCalibration | None = None
        self._belt: BeltPattern | None = None
        self._phase: str | None = None
        self._phase_t0_s = 0.0
        self._phase_duration_s: float | None = None
        self._hold_progress: float | None = None  # set_hold_progress: the adaptive phase's hold
        self._gaze: GazeSample | None = None
        self._gaze_source = ""
        self._gaze_seq = 0
        # robot
        self._odom: Odometry | None = None
        self._base: BaseState | None = None
        self._armed = False
        self._reason = "not armed"
        self._bump_latched = False
        self._safety_source = "events"
        self._external_safety: dict[str, Any] | None = None
        # link and session
        self._link: dict[str, Any] = {"state": "unknown", "rtt_ms": None, "detail": ""}
        self._link_wall_s: float | None = None
        self._session: dict[str, Any] = {}
        self._ended = False
        self._events: deque[Event] = deque(maxlen=self.config.max_events)
        self._event_counts: dict[str, int] = {}
        # the page's requests and the server's errors
        self._requests = {"arm": 0, "stop": 0, "gaze": 0, "takeover": 0}
        self._on_takeover: Callable[[str], Any] | None = None
        self._control: dict[str, Any] | None = None  # who holds the robot's control lease (set_control)
        self._last_request: dict[str, Any] | None = None
        self._callback_errors = 0
        self._bad_requests: dict[str, int] = {}
        self._ignored_messages = 0
        self._listeners: list[Callable[[], None]] = []
        self._listener_errors = 0
        # the dwell targets' requests (connect_requests) and state (_init_dwell)
        self._on_next: OnNext | None = None
        self._on_clutch: OnClutch | None = None
        self._on_mode: OnMode | None = None
        self._on_waypoint: OnWaypoint | None = None
        self._init_dwell()
        # the map panel and the waypoint mode (mapnav: ui/mapview.py)
        self._map = MapState()

    # -- wiring ---------------------------------------------------------------------------------
    def connect_requests(
        self,
        on_arm: OnArm | None = None,
        on_stop: OnStop | None = None,
        on_gaze: OnGaze | None = None,
        on_next: OnNext | None = None,
        on_clutch: OnClutch | None = None,
        on_mode: OnMode | None = None,
        on_waypoint: OnWaypoint | None = None,
    ) -> None:
        """Set (or replace) the callbacks that carry the page's requests; None leaves one as is.
        ``on_next(source)`` ends the calibration phase now, ``on_clutch(drive)`` rest (False) or
        drive (True), ``on_mode(mode)`` one of ``MODES``, ``on_waypoint(u, v)`` a confirmed
        waypoint (a floor dwell then GO, or the map panel) in normalised camera image coordinates.
        All run on the calling (server or bus) thread: queue them to the owning thread."""
        with self._lock:
            if on_arm is not None:
                self._on_arm = on_arm
            if on_stop is not None:
                self._on_stop = on_stop
            if on_gaze is not None:
                self._on_gaze = on_gaze
            if on_next is not None:
                self._on_next = on_next
            if on_clutch is not None:
                self._on_clutch = on_clutch
            if on_mode is not None:
                self._on_mode = on_mode
            if on_waypoint is not None:
                self._on_waypoint = on_waypoint

    def connect_takeover(self, on_takeover: Callable[[str], Any]) -> None:
        """The callback of the page's TAKE OVER button (a live operator asks the robot for the
        control lease with ``takeover``; see ``act/lease.py``)."""
        with self._lock:
            self._on_takeover = on_takeover

    def add_update_listener(self, fn: Callable[[], None]) -> Callable[[], None]:
        """Call ``fn()`` (on the feeding thread, outside the lock) whenever a new camera frame or
        gaze point arrives, so a server can push it at once instead of polling. Returns a function
        that removes the listener. ``fn`` must be quick and must not block."""
        with self._lock:
            self._listeners = [*self._listeners, fn]

        def remove() -> None:
            with self._lock:
                self._listeners = [f for f in self._listeners if f is not fn]

        return remove

    def _notify(self) -> None:
        for fn in self._listeners:  # a copy-on-write list: safe to iterate without the lock
            try:
                fn()
            except Exception:
                log.exception("display update listener %r failed", fn)
                with self._lock:
                    self._listener_errors += 1

    # -- bus input ------------------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any) -> None:
        """A bus subscriber: keep what the display shows. Unknown topics are ignored cheaply."""
        if topic == keys.CAMERA_IMAGE and isinstance(msg, CameraFrame):
            self._on_frame(msg)
        elif topic == keys.OPERATOR_COG and isinstance(msg, CenterOfGravity):
            with self._lock:
                self._cog = msg
                self._tick(msg.t_s)
        elif topic == keys.BELT_PATTERN and isinstance(msg, BeltPattern):
            with self._lock:
                self._belt = msg
                self._tick(msg.t_s)
        elif topic == keys.BASE_ODOM and isinstance(msg, Odometry):
            with self._lock:
                self._odom = msg
                self._tick(msg.t_s)
        elif topic == keys.BASE_STATE and isinstance(msg, BaseState):
            with self._lock:
                self._base = msg
                self._tick(msg.t_s)
        elif topic == keys.OPERATOR_GAZE and isinstance(msg, GazeSample):
            with self._lock:
                self._gaze = msg
                self._gaze_source = "bus"
                self._gaze_seq += 1
                self._tick(msg.t_s)
                acts = self._dwell_step_locked(msg)
            self._dwell_dispatch(acts, EventKind.DWELL)
            self._notify()
            return
        elif topic == keys.EVENTS and isinstance(msg, Event):
            self._on_event(msg)
        elif topic in MAP_TOPICS:
            self._on_map_message(topic, msg)
        elif topic in (
            keys.CAMERA_IMAGE,
            keys.OPERATOR_COG,
            keys.BELT_PATTERN,
            keys.BASE_ODOM,
            keys.BASE_STATE,
            keys.OPERATOR_GAZE,
            keys.EVENTS,
        ):
            with self._lock:
                self._ignored_messages += 1  # a known topic with an unexpected payload
            return
        else:
            return
        with self._lock:
            acts = self._dwell_step_locked(None)  # time passed: gaze loss, look-away
        self._dwell_dispatch(acts, EventKind.DWELL)

    # -- the map panel and the waypoint mode (mapnav; the substance is ui/mapview.py) ---------------
    def _on_map_message(self, topic: str, msg: Any) -> None:
        with self._lock:
            t = self._map.on_message(topic, msg)
            if t is None:
                self._ignored_messages += 1
            else:
                self._tick(t)

    def set_camera_model(self, camera: Any) -> None:
        """The camera model the planned path is projected into the camera view with
        (``perceive/camera_model.CameraModel``, or anything with its ``ground_to_image``; until
        it is set, the path is drawn on the map only)."""
        with self._lock:
            self._map.camera = camera

    def map_snapshot(self) -> dict[str, Any]:
        """The map panel's JSON (``ui/mapview.MapState.snapshot``)."""
        with self._lock:
            return _clean(self._map.snapshot())

    def map_png(self) -> tuple[int, bytes] | None:
        """``(grid_seq, PNG)`` of the latest occupancy grid, None before the first map."""
        with self._lock:
            return self._map.png()

    def _tick(self, t_s: float) -> None:
        """Advance the hub's "now" (the newest session stamp seen). Call with the lock held."""
        if math.isfinite(t_s) and t_s > self._now_s:
            self._now_s = t_s

    def _on_frame(self, frame: CameraFrame) -> None:
        if frame.jpeg is None:
            # Raw-only frames are for in-process perception; the display needs the JPEG the
            # camera already made, and does not spend the session's CPU encoding one.
            with self._lock:
                self._frames_without_jpeg += 1
            return
        with self._lock:
            self._jpeg = bytes(frame.jpeg)
            self._frame_seq += 1
            self._frame_meta = {"t_s": frame.t_s, "width": frame.width, "height": frame.height, "camera_seq": frame.seq}
            self._frame_times.append(frame.t_s)
            self._tick(frame.t_s)
        self._notify()

    def _on_event(self, ev: Event) -> None:
        with self._lock:
            self._tick(ev.t_s)
            self._events.appendleft(ev)
            self._event_counts[ev.kind] = self._event_counts.get(ev.kind, 0) + 1
            kind = ev.kind
            if kind == EventKind.OPERATOR_PHASE:
                # the event's own duration if it carries one, else the one the runner gave
                d = ev.data.get("duration_s") if isinstance(ev.data, dict) else None
                if isinstance(d, bool) or not isinstance(d, (int, float)):
                    d = self._durations.get(ev.detail)
                self._begin_phase_locked(ev.detail, d, ev.t_s)
            elif kind == EventKind.OPERATOR_CALIBRATED:
                cal = self._calibration_from_data(ev.data)
                if cal is not None:
                    self._calibration = cal
            elif kind == EventKind.SAFETY_ARMED:
                self._armed = True
                self._reason = "armed"
            elif kind == EventKind.SAFETY_STOP:
                self._armed = False
                self._reason = ev.detail or "stopped"
            elif kind == EventKind.SAFETY_BUMP_STOP:
                self._bump_latched = True
            elif kind == EventKind.SAFETY_BUMP_RELEASED:
                self._bump_latched = False
            elif kind == EventKind.SESSION_END:
                self._ended = True

    @staticmethod
    def _calibration_from_data(data: dict) -> OperatorCalibration | None:
        names = (
            "neutral_x_m",
            "neutral_y_m",
            "range_right_m",
            "range_left_m",
            "range_forward_m",
            "range_back_m",
            "dead_zone",
        )
        if not isinstance(data, dict) or not all(n in data for n in names):
            return None
        try:
            return OperatorCalibration(**{n: float(data[n]) for n in names})
        except (TypeError, ValueError):
            return None

    # -- setters for the runner -----------------------------------------------------------------
    def set_calibration(self, calibration: OperatorCalibration | None) -> None:
        """The operator's calibration (neutral, ranges, dead zone) for the lean indicator."""
        with self._lock:
            self._calibration = calibration

    def begin_phase(self, phase: str, duration_s: float | None, t_s: float | None = None) -> None:
        """Show a calibration phase (or ``drive``) lasting ``duration_s`` seconds from ``t_s``
        (default: the newest stamp seen). The ``operator.phase`` event does the same from the bus."""
        with self._lock:
            t = self._now_s if t_s is None else float(t_s)
            self._tick(t)
            self._begin_phase_locked(phase, duration_s, t)

    def _begin_phase_locked(self, phase: str, duration_s: float | None, t_s: float) -> None:
        self._phase = phase
        self._phase_t0_s = t_s
        d = _finite_or_none(duration_s)
        self._phase_duration_s = d if d is not None and d > 0 else None
        if self._hold_progress is not None:
            self._hold_progress = 0.0  # a new phase of an adaptive script: its hold starts again

    def set_hold_progress(self, progress: float | None) -> None:
        """The adaptive calibration's steady hold in the current phase, 0..1
        (``CalibrationScript.hold_progress``): the phase ends on the hold, not on a timer, so the
        progress bar shows the hold instead of the time to the phase's timeout. None: the timer."""
        p = _finite_or_none(progress)
        with self._lock:
            self._hold_progress = None if p is None else min(1.0, max(0.0, p))

    def set_link(self, state: str, rtt_ms: float | None = None, detail: str = "") -> None:
        """The link to the robot: ``state`` is ``connected``, ``lost`` or ``local`` (one process);
        ``rtt_ms`` the latest round trip in milliseconds, or None if unknown."""
        if state not in ("connected", "lost", "local", "unknown"):
            raise ValueError(f"link state must be connected, lost, local or unknown, got {state!r}")
        with self._lock:
            self._link = {"state": state, "rtt_ms": _finite_or_none(rtt_ms), "detail": str(detail)}
            self._link_wall_s = self._wall()

    def set_safety(self, armed: bool, reason: str, bump_latched: bool = False, cliff: bool = False) -> None:
        """The robot's safety state as its node reports it (a live runner's ``robot/status``).
        Once set, it replaces the state followed from the safety events."""
        with self._lock:
            self._external_safety = {
                "armed": bool(armed),
                "reason": str(reason),
                "bump_latched": bool(bump_latched),
                "cliff": bool(cliff),
            }
            self._safety_source = "robot"

    def set_control(
        self,
        holder: str | None,
        mine: bool,
        me: str = "",
        expires_in_s: float | None = None,
        refused: int | None = None,
    ) -> None:
        """Who holds the robot's control lease (a live runner, from ``robot/status``): ``holder``
        (None: nobody), whether it is this program (``mine``, and its name ``me``)."""
        with self._lock:
            self._control = {
                "holder": None if holder is None else str(holder),
                "mine": bool(mine),
                "me": str(me),
                "expires_in_s": _finite_or_none(expires_in_s),
                "refused": int(refused) if isinstance(refused, int) else None,
            }

    def set_session_info(self, **info: Any) -> None:
        """Free key/values for the clinician panel (profile, seed, speed...); merged, JSON-ready."""
        with self._lock:
            self._session.update(info)

    def note_bad_request(self, endpoint: str) -> None:
        """Count a malformed request (the server calls this; the page shows the counts)."""
        with self._lock:
            self._bad_requests[endpoint] = self._bad_requests.get(endpoint, 0) + 1

    # -- requests from the page -----------------------------------------------------------------
    def request_arm(self, source: str = "display") -> bool:
        """The clinician pressed ARM. Returns False if no one listens or the callback failed."""
        with self._lock:
            self._requests["arm"] += 1
            self._last_request = {"kind": "arm", "source": source, "wall_s": self._wall(), "t_s": self._now_s}
            cb = self._on_arm
        return self._call(cb, source)

    def request_stop(self, reason: str = "stop pressed on the display") -> bool:
        """The clinician pressed STOP. Returns False if no one listens or the callback failed."""
        with self._lock:
            self._requests["stop"] += 1
            self._last_request = {"kind": "stop", "source": reason, "wall_s": self._wall(), "t_s": self._now_s}
            self._selection.cancel(self._now_s)  # STOP clears a proposed waypoint
            cb = self._on_stop
        return self._call(cb, reason)

    def request_takeover(self, source: str = "display") -> bool:
        """The clinician pressed TAKE OVER. Returns False if no one listens or the callback failed."""
        with self._lock:
            self._requests["takeover"] += 1
            self._last_request = {"kind": "takeover", "source": source, "wall_s": self._wall(), "t_s": self._now_s}
            cb = self._on_takeover
        return self._call(cb, source)

    def push_gaze(self, x: float, y: float) -> bool:
        """A mouse (or other) gaze point from the page, normalised to the camera view:
        (0, 0) top-left, (1, 1) bottom-right. Non-finite values raise ValueError."""
        x, y = float(x), float(y)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError("gaze coordinates must be finite")
        with self._lock:
            self._requests["gaze"] += 1
            cb = self._on_gaze
        return self._call(cb, x, y)

    def _call(self, cb: Callable[..., Any] | None, *args: Any) -> bool:
        if cb is None:
            return False
        try:
            cb(*args)
        except Exception:
            log.exception("display request callback %r failed", cb)
            with self._lock:
                self._callback_errors += 1
            return False
        return True

    # -- output for the server ------------------------------------------------------------------
    @property
    def frame_seq(self) -> int:
        """How many JPEG frames the hub has received; changes when a new frame arrives."""
        with self._lock:
            return self._frame_seq

    @property
    def gaze_seq(self) -> int:
        """How many gaze samples the hub has received from the bus."""
        with self._lock:
            return self._gaze_seq

    def frame(self) -> tuple[int, bytes] | None:
        """The latest camera frame as ``(frame_seq, jpeg)``, or None before the first one."""
        with self._lock:
            if self._jpeg is None:
                return None
            return self._frame_seq, self._jpeg

    def gaze(self) -> dict[str, Any] | None:
        """The latest gaze point, or None if there is none or it is older than ``gaze_fresh_ms``."""
        with self._lock:
            return self._gaze_locked()

    def _gaze_locked(self) -> dict[str, Any] | None:
        g = self._gaze
        if g is None or (self._now_s - g.t_s) * 1000.0 > self.config.gaze_fresh_ms:
            return None
        return {
            "seq": self._gaze_seq,
            "t_s": g.t_s,
            "x": float(g.x),
            "y": float(g.y),
            "valid": bool(g.valid),
            "source": self._gaze_source,
        }

    def status(self) -> dict[str, Any]:
        """A JSON-ready snapshot of everything the page shows (see ``docs`` in ``server.py``)."""
        with self._lock:
            return _clean(
                {
                    "t_s": self._now_s,
                    "ended": self._ended,
                    "camera": self._camera_locked(),
                    "cog": self._cog_locked(),
                    "belt": None
                    if self._belt is None
                    else {
                        "t_s": self._belt.t_s,
                        "intensities": [int(v) for v in np.asarray(self._belt.intensities).ravel()],
                    },
                    "motion": None
                    if self._odom is None
                    else {
                        "t_s": self._odom.t_s,
                        "v_mps": float(self._odom.v_mps),
                        "omega_radps": float(self._odom.omega_radps),
                    },
                    "base": self._base_locked(),
                    "safety": self._safety_locked(),
                    "phase": self._phase_locked(),
                    "link": self._link_locked(),
                    "control": None if self._control is None else dict(self._control),
                    "gaze": self._gaze_locked(),
                    "dwell": self._dwell_locked(),
                    "waypoint": self._map.waypoint(),  # mapnav: mode, state and the path in the camera view
                    "events": [
                        {"t_s": e.t_s, "kind": e.kind, "detail": e.detail, "source": e.source} for e in self._events
                    ],
                    "event_counts": dict(self._event_counts),
                    "session": dict(self._session),
                    "requests": {
                        **self._requests,
                        "last": None if self._last_request is None else dict(self._last_request),
                    },
                    "errors": {
                        "bad_requests": sum(self._bad_requests.values()),
                        "bad_requests_by_endpoint": dict(self._bad_requests),
                        "callback_errors": self._callback_errors,
                        "listener_errors": self._listener_errors,
                        "ignored_messages": self._ignored_messages,
                        "frames_without_jpeg": self._frames_without_jpeg,
                    },
                }
            )

    def _camera_locked(self) -> dict[str, Any] | None:
        if self._frame_meta is None:
            return None
        ts = self._frame_times
        fps = None
        if len(ts) >= 2 and ts[-1] > ts[0]:
            fps = (len(ts) - 1) / (ts[-1] - ts[0])
        return {"seq": self._frame_seq, "fps": fps, **self._frame_meta}

    def _cog_locked(self) -> dict[str, Any] | None:
        c = self._cog
        if c is None:
            return None
        cal = self._calibration
        if cal is not None:
            lx, ly = cal.normalise(c.x_m, c.y_m)  # before the dead zone, -1..1
            dz = cal.dead_zone
        else:
            r = self.config.uncalibrated_range_m
            lx = max(-1.0, min(1.0, c.x_m / r))
            ly = max(-1.0, min(1.0, c.y_m / r))
            dz = self.config.default_dead_zone
        return {
            "t_s": c.t_s,
            "x_m": float(c.x_m),
            "y_m": float(c.y_m),
            "nx": float(c.nx),
            "ny": float(c.ny),
            "lean_x": float(lx),
            "lean_y": float(ly),
            "dead_zone": float(dz),
            "calibrated": cal is not None,
            "valid": bool(c.valid),
            "total_load": float(c.total_load),
        }

    def _base_locked(self) -> dict[str, Any] | None:
        b = self._base
        if b is None:
            return None
        try:
            mode = BaseMode(b.mode).name
        except ValueError:
            mode = f"unknown ({b.mode})"
        pct = 100.0 * b.battery_charge_mah / b.battery_capacity_mah if b.battery_capacity_mah > 0 else None
        return {
            "t_s": b.t_s,
            "mode": mode,
            "bump": [bool(b.bump_left), bool(b.bump_right)],
            "wheel_drop": [bool(b.wheel_drop_left), bool(b.wheel_drop_right)],
            "cliffs": [bool(c) for c in b.cliffs],
            "voltage_v": b.voltage_mv / 1000.0,
            "current_ma": int(b.current_ma),
            "battery_pct": None if pct is None else max(0.0, min(100.0, pct)),
            "battery_charge_mah": int(b.battery_charge_mah),
            "battery_capacity_mah": int(b.battery_capacity_mah),
        }

    def _safety_locked(self) -> dict[str, Any]:
        b = self._base
        if self._external_safety is not None:
            s = dict(self._external_safety)
        else:
            s = {
                "armed": self._armed,
                "reason": self._reason,
                "bump_latched": self._bump_latched,
                "cliff": bool(b is not None and b.any_cliff),
            }
        s["wheel_drop"] = bool(b is not None and b.any_wheel_drop)
        s["bumper_pressed"] = bool(b is not None and b.any_bump)
        s["source"] = self._safety_source
        # One line for people: what stops the robot now, most serious first.
        if not s["armed"]:
            s["summary"] = f"STOPPED: {s['reason']}"
        elif s["wheel_drop"]:
            s["summary"] = "ARMED, wheel drop"
        elif s["bump_latched"]:
            s["summary"] = "ARMED, bump stop: return to neutral"
        elif s["cliff"]:
            s["summary"] = "ARMED, cliff: forward blocked"
        else:
            s["summary"] = "ARMED"
        return s

    def _phase_locked(self) -> dict[str, Any] | None:
        p = self._phase
        if p is None:
            return None
        elapsed = max(0.0, self._now_s - self._phase_t0_s)
        d = self._phase_duration_s
        big, small = PHASE_INSTRUCTIONS.get(p, (p, ""))
        calibrating = p in PHASE_ORDER
        shown = calibrating or (p == Phase.DRIVE and elapsed < self.config.drive_banner_s)
        out: dict[str, Any] = {
            "name": p,
            "calibrating": calibrating,
            "show": shown,
            "instruction": big,
            "detail": small,
            "step": PHASE_ORDER.index(p) + 1 if calibrating else None,
            "steps": len(PHASE_ORDER),
            "elapsed_s": elapsed,
            "duration_s": d,
            "progress": None if d is None or not calibrating else min(1.0, elapsed / d),
            "hold": None,  # the adaptive phase's steady hold (set_hold_progress): the bar shows it
        }
        if calibrating and self._hold_progress is not None:
            out["progress"] = out["hold"] = self._hold_progress
        return out

    def _link_locked(self) -> dict[str, Any]:
        link = dict(self._link)
        age = None if self._link_wall_s is None else self._wall() - self._link_wall_s
        link["age_s"] = age
        if link["state"] == "connected" and age is not None and age * 1000.0 > self.config.link_stale_ms:
            link["state"] = "lost"
            link["detail"] = f"no link report for {age:.1f} s"
        return link

    # -- dwell targets: the display operated by gaze (ui/dwell.py) ---------------------------------
    def _init_dwell(self) -> None:
        cfg = self.config
        self._layout = cfg.layout
        self._dwell = DwellMachine(cfg.layout.targets, cfg.dwell)
        self._clutch_drive = True
        self._mode = MODES[0]
        self._pending_events: list[Event] = []
        self._waypoint: dict[str, Any] | None = None  # the last waypoint sent (confirmed)
        self._selection = WaypointSelection(cfg.layout.camera, cfg.proposal)  # the floor's proposal
        self._requests.update({"next": 0, "clutch": 0, "mode": 0, "waypoint": 0})

    def _armed_locked(self) -> bool:
        if self._external_safety is not None:
            return bool(self._external_safety["armed"])
        return self._armed

    def _dwell_enable_locked(self) -> None:
        """Which targets are live now: NEXT while calibrating, the floor in waypoint mode, ARM
        while stopped; the look-away stop while armed with the clutch in drive. Lock held."""
        m = self._dwell
        names = m.targets
        if "next" in names:
            m.set_enabled("next", self._phase in PHASE_ORDER)
        if "floor" in names:
            m.set_enabled("floor", self._mode == "waypoint")
        if "arm" in names:
            m.set_enabled("arm", not self._armed_locked())
        if CONFIRM in names:  # GO: a proposal is pending (never with NEXT, whose place it takes)
            live = self._mode == "waypoint" and self._selection.confirm_live(self._now_s)
            m.set_enabled(CONFIRM, live and not ("next" in names and m.enabled("next")))
        m.set_driving(self._armed_locked() and self._clutch_drive, self._now_s)

    def _dwell_step_locked(self, g: GazeSample | None) -> list[Activation]:
        """Advance the dwell state to the hub's now (with the sample ``g``). Lock held."""
        m = self._dwell
        self._dwell_enable_locked()
        if not self.config.gaze_operates:
            return []
        if g is None:
            return m.step(self._now_s)
        return m.step(g.t_s, g.x, g.y, g.valid)

    def _dwell_dispatch(self, acts: list[Activation], kind: str) -> None:
        """Carry out activations (outside the lock): the callbacks, and an event for the bus."""
        for a in acts:
            self._activate(a.name, kind, a.x, a.y, a.t_s, a.dwell_ms)

    def _activate(self, name: str, kind: str, x: float, y: float, t_s: float, dwell_ms: float) -> bool:
        data: dict[str, Any] = {"x": x, "y": y}
        if kind == EventKind.DWELL:
            data["dwell_ms"] = dwell_ms
        how = "dwell" if kind == EventKind.DWELL else "click"
        detail = name
        if name not in (FLOOR, CONFIRM):
            with self._lock:
                self._selection.cancel(self._now_s)  # any other target clears the floor's proposal
        if name == LOOK_AWAY:
            kind, detail = EventKind.LOOK_AWAY, "looked away from the display while driving"
            ok = self.request_stop(detail)
        elif name == "stop":
            ok = self.request_stop(f"STOP by {how} on the display")
        elif name == "arm":
            ok = self.request_arm(f"display {how}")
        elif name == "next":
            ok = self.request_next(f"display {how}")
        elif name == "clutch":
            with self._lock:
                drive = not self._clutch_drive
            ok = self.request_clutch(drive)
            detail = f"clutch {'drive' if drive else 'rest'}"
        elif name == "mode":
            with self._lock:
                mode = MODES[(MODES.index(self._mode) + 1) % len(MODES)]
            ok = self.request_mode(mode)
            detail = f"mode {mode}"
        elif name in (FLOOR, CONFIRM):  # the floor proposes, GO confirms (ui/proposal.py)
            with self._lock:
                uv = display_to_camera(x, y, self._layout.camera) if name == FLOOR else None
                send = self._selection.activate(name, t_s, x, y)
                proposed = self._selection.pending(t_s) if name == FLOOR else None
            if send is not None:
                ok = self.request_waypoint(*send)
                data.update(u=send[0], v=send[1])
            else:
                ok = proposed is not None
                if uv is not None:
                    data.update(u=uv[0], v=uv[1], proposed=True)
        else:
            return False
        with self._lock:
            self._pending_events.append(
                Event(t_s=t_s, kind=kind, detail=detail, source="display", data={**data, "delivered": ok})
            )
        return ok

    def take_events(self) -> list[Event]:
        """The display's own events since the last call (target activations by dwell or click,
        look-away stops), for the runner to publish on ``events`` from the bus's thread."""
        with self._lock:
            out, self._pending_events = self._pending_events, []
        return out

    def request_target(self, name: str, x: float | None = None, y: float | None = None) -> bool:
        """The clinician clicked a target of the layout (``floor`` at display point ``x, y``).
        Unknown names raise KeyError; a disabled target does nothing (False)."""
        with self._lock:
            if name not in self._dwell.targets:
                raise KeyError(f"no display target {name!r}")
            self._dwell_enable_locked()  # the enabled states of now
            enabled = self._dwell.enabled(name)
            t = self._now_s
            if x is None or y is None:
                r = self._dwell.targets[name].rect
                x, y = r.x + r.w / 2, r.y + r.h / 2
        if not enabled:
            return False
        return self._activate(name, EventKind.TARGET_CLICK, float(x), float(y), t, 0.0)

    def request_next(self, source: str = "display") -> bool:
        """End the current calibration phase now ("ready / next")."""
        with self._lock:
            self._requests["next"] += 1
            self._last_request = {"kind": "next", "source": source, "wall_s": self._wall(), "t_s": self._now_s}
            cb = self._on_next
        return self._call(cb, source)

    def request_clutch(self, drive: bool) -> bool:
        """The rest/drive clutch: in rest (False) leaning does nothing. The hub shows what was
        asked for once a listener took it."""
        with self._lock:
            self._requests["clutch"] += 1
            self._last_request = {"kind": "clutch", "source": "drive" if drive else "rest", "wall_s": self._wall()}
            cb = self._on_clutch
        ok = self._call(cb, bool(drive))
        if ok:
            with self._lock:
                self._clutch_drive = bool(drive)
        return ok

    def request_mode(self, mode: str) -> bool:
        """Switch the drive mode (``lean`` or ``waypoint``)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        with self._lock:
            self._requests["mode"] += 1
            self._last_request = {"kind": "mode", "source": mode, "wall_s": self._wall(), "t_s": self._now_s}
            cb = self._on_mode
        ok = self._call(cb, mode)
        if ok:
            with self._lock:
                self._mode = mode
        return ok

    def request_waypoint(self, u: float, v: float) -> bool:
        """A waypoint on the floor, in normalised camera image coordinates, sent at once (the map
        panel's deliberate click, and GO confirming a proposal; a floor dwell only proposes)."""
        u, v = float(u), float(v)
        if not (math.isfinite(u) and math.isfinite(v) and 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
            raise ValueError(f"a waypoint must be within the camera image (0..1), got ({u}, {v})")
        with self._lock:
            self._requests["waypoint"] += 1
            self._last_request = {"kind": "waypoint", "source": "display", "wall_s": self._wall(), "t_s": self._now_s}
            self._waypoint = {"u": u, "v": v, "t_s": self._now_s}
            cb = self._on_waypoint
        return self._call(cb, u, v)

    def _dwell_locked(self) -> dict[str, Any]:
        m = self._dwell
        snap = m.snapshot()
        return {
            "operates": self.config.gaze_operates,
            "pointer_gaze": self._on_gaze is not None,  # the page's pointer is the gaze (watch --gaze mouse)
            "layout": self._layout.to_dict(),
            "enabled": {n: m.enabled(n) for n in m.targets},
            "dwell_ms": {n: m.dwell_ms(n) for n in m.targets},
            "lock_on_ms": m.config.lock_on_ms,
            "seen": m.samples > 0,
            "clutch": "drive" if self._clutch_drive else "rest",
            "mode": self._mode,
            "waypoint": None if self._waypoint is None else dict(self._waypoint),
            "selection": self._selection.snapshot(self._now_s),  # the floor's proposal (ui/proposal.py)
            **snap,
        }

    # -- end of the dwell targets ------------------------------------------------------------------
