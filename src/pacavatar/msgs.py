"""Messages: the only things components exchange.

Every component of the perceiving-acting cycle talks to the others through these records, never
through each other's internals, so the same components run in one process on a simulated clock
(``nodes/session.py``) and on two machines over a bus.

Conventions that hold for every message:

* ``t_s`` is the session clock in seconds (simulated time in lockstep runs, monotonic wall time in
  live runs). It is the time the reading was *taken*, not the time it was handled.
* Units are in field names (``_m``, ``_rad``, ``_mps``, ``_mm``, ``_mv``...).
* Frames of reference: the world and odometry frames are right-handed, x forward / y left for the
  robot, angles counter-clockwise positive (ROS REP 103). The operator's centre of gravity uses the
  mattress frame of ``shared/protocols/boards.md``: x to the operator's right, y forward.
* Arrays are numpy arrays with the dtype given in the field comment. Messages are frozen; do not
  mutate the arrays they carry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "BaseMode",
    "BaseState",
    "BeltPattern",
    "CameraFrame",
    "CenterOfGravity",
    "Event",
    "GazeSample",
    "LeanPrediction",
    "LaserScan",
    "Odometry",
    "Pose2D",
    "PressureFrame",
    "WheelCommand",
    "SlamMap",
    "SlamPrior",
    "OccupancyGrid",
    "N_FSR",
    "N_BELT",
    "Phase",
    "DisplayGeometry",
    "Fixation",
    "OperatorCalibration",
    "ControlRequest",
    "EventKind",
    "PerceptualGraph",
]

N_FSR = 16
"""Force-sensing resistors on the mattress (FSR16 board)."""
N_BELT = 8
"""Vibration motors on the belt (VIB8 board)."""


class Phase:
    """The phases of a session, as the display instructs the operator (``operator.phase`` events).

    Plain strings (they travel in events and recordings as they are); ``SETTLE`` is the second
    between the last lean and driving, in which the operator returns to neutral.
    """

    EMPTY = "empty"
    NEUTRAL = "neutral"
    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    SETTLE = "settle"
    DRIVE = "drive"
    LEANS = (FORWARD, BACK, LEFT, RIGHT)
    CALIBRATION = (EMPTY, NEUTRAL, FORWARD, BACK, LEFT, RIGHT)


@dataclass(frozen=True, slots=True)
class PressureFrame:
    """One sample of the 16 FSRs, raw 12-bit ADC counts (0..4095, larger = more force).

    Channel ``k`` lies at row ``k // 4`` (row 0 at the operator's front) and column ``k % 4``
    (column 0 on the operator's left), as in ``boards.md``.
    """

    t_s: float
    seq: int
    counts: np.ndarray  # (16,) uint16
    board_time_us: int = 0


@dataclass(frozen=True, slots=True)
class CenterOfGravity:
    """The operator's centre of gravity on the mattress, metres, mattress frame.

    ``x_m`` to the operator's right, ``y_m`` forward. ``nx``/``ny`` are the same position
    normalised by the operator's calibrated range of motion in that direction, after the dead zone
    (-1..1); equation (1) is applied to those. ``valid`` is False when the operator is not on the
    mattress (total load below the presence threshold).
    """

    t_s: float
    x_m: float
    y_m: float
    total_load: float
    nx: float = 0.0
    ny: float = 0.0
    valid: bool = True


@dataclass(frozen=True, slots=True)
class WheelCommand:
    """A Create 2 Drive PWM command (opcode 146): right wheel first, each -255..255.

    ``seq`` increases by one per command its sender sends; ``t_s`` is when it was issued.
    """

    t_s: float
    seq: int
    right_pwm: int
    left_pwm: int


class BaseMode(IntEnum):
    """Open Interface modes (packet 35)."""

    OFF = 0
    PASSIVE = 1
    SAFE = 2
    FULL = 3


@dataclass(frozen=True, slots=True)
class BaseState:
    """What the mobile base reports (from Create 2 sensor packets).

    Encoder counts are the raw int16 cumulative counts of packets 43/44 (they wrap).
    ``cliffs`` is (left, front-left, front-right, right).
    """

    t_s: float
    mode: int  # BaseMode value
    bump_left: bool
    bump_right: bool
    wheel_drop_left: bool
    wheel_drop_right: bool
    cliffs: tuple[bool, bool, bool, bool]
    left_encoder: int
    right_encoder: int
    voltage_mv: int
    current_ma: int
    battery_charge_mah: int
    battery_capacity_mah: int
    requested_right_mmps: int = 0
    requested_left_mmps: int = 0

    @property
    def any_bump(self) -> bool:
        return self.bump_left or self.bump_right

    @property
    def any_wheel_drop(self) -> bool:
        return self.wheel_drop_left or self.wheel_drop_right

    @property
    def any_cliff(self) -> bool:
        return any(self.cliffs)


@dataclass(frozen=True, slots=True)
class Odometry:
    """Dead-reckoned pose of the base in its odometry frame, from the wheel encoders."""

    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    omega_radps: float


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A 2-D pose (world frame unless the topic says otherwise)."""

    t_s: float
    x_m: float
    y_m: float
    theta_rad: float


@dataclass(frozen=True, slots=True)
class LaserScan:
    """One revolution of a planar laser scanner, as ROS ``sensor_msgs/LaserScan``.

    Bearing of ``ranges_m[i]`` is ``angle_min_rad + i * angle_increment_rad``, counter-clockwise
    from the scanner's forward axis. Invalid returns follow ROS REP 117: ``nan`` for a sample the
    device flagged as invalid (distance 0 on the G4), ``+inf`` for no return within
    ``range_max_m``, ``-inf`` for a return closer than ``range_min_m``; select usable points with
    ``np.isfinite(ranges_m)``. ``t_s`` is the time of
    the first sample; sample ``i`` was taken at ``t_s + i * time_increment_s``.
    """

    t_s: float
    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: np.ndarray  # (n,) float32
    range_min_m: float
    range_max_m: float
    scan_time_s: float
    time_increment_s: float = 0.0
    intensities: np.ndarray | None = None

    @property
    def angles_rad(self) -> np.ndarray:
        return self.angle_min_rad + self.angle_increment_rad * np.arange(len(self.ranges_m), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera image, JPEG-encoded (``jpeg``) and/or raw RGB (``rgb``, (h, w, 3) uint8)."""

    t_s: float
    width: int
    height: int
    jpeg: bytes | None = None
    rgb: np.ndarray | None = None
    seq: int = 0


@dataclass(frozen=True, slots=True)
class BeltPattern:
    """Intensities for the 8 belt motors (0..255), motor 0 at the front, clockwise from above.

    ``ttl_ms`` is the board-side time-to-live: the belt stops by itself if no newer pattern
    arrives in time (``boards.md``).
    """

    t_s: float
    intensities: np.ndarray  # (8,) uint8
    ttl_ms: int = 250


@dataclass(frozen=True, slots=True)
class GazeSample:
    """A gaze point normalised to the display area: (0, 0) top-left, (1, 1) bottom-right."""

    t_s: float
    x: float
    y: float
    valid: bool = True


@dataclass(frozen=True, slots=True)
class DisplayGeometry:
    """The display the gaze is normalised to, and where the eye is.

    Default: a 24-inch 16:9 monitor (531 x 299 mm) seen from 600 mm, the size the 4C is made for.
    """

    width_mm: float = 531.0
    height_mm: float = 299.0
    viewing_distance_mm: float = 600.0

    def to_mm(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised display coordinates -> mm from the display centre (x right, y down)."""
        return (np.asarray(x) - 0.5) * self.width_mm, (np.asarray(y) - 0.5) * self.height_mm

    def angle_between_deg(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        """Visual angle (deg) between gaze points (x0, y0) and (x1, y1) on the display, seen from
        the eye at ``viewing_distance_mm`` in front of the display centre."""
        ax, ay = self.to_mm(x0, y0)
        bx, by = self.to_mm(x1, y1)
        d = self.viewing_distance_mm
        # gaze direction vectors a = (ax, ay, d), b = (bx, by, d); angle = atan2(|a x b|, a . b)
        cx = ay * d - d * by
        cy = d * bx - ax * d
        cz = ax * by - ay * bx
        cross = np.sqrt(cx * cx + cy * cy + cz * cz)
        dot = ax * bx + ay * by + d * d
        return np.asarray(np.degrees(np.arctan2(cross, dot)))


@dataclass(frozen=True, slots=True)
class Fixation:
    """A fixation: first and last sample times (session clock, s) and its centroid (normalised)."""

    start_s: float
    end_s: float
    x: float
    y: float
    n_samples: int

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True, slots=True)
class OperatorCalibration:
    """One operator's neutral posture, range of motion per direction, and dead zone (metres).

    ``dead_zone`` is a fraction of the range (0..0.5) inside which a lean counts as no lean.
    """

    neutral_x_m: float = 0.0
    neutral_y_m: float = 0.0
    range_right_m: float = 0.06
    range_left_m: float = 0.06
    range_forward_m: float = 0.06
    range_back_m: float = 0.05
    dead_zone: float = 0.08

    def __post_init__(self) -> None:
        for name in ("range_right_m", "range_left_m", "range_forward_m", "range_back_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"OperatorCalibration.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.dead_zone < 0.9:
            raise ValueError(f"OperatorCalibration.dead_zone must be in [0, 0.9), got {self.dead_zone}")

    def normalise(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Lean relative to neutral divided by the range in that direction, clipped to -1..1,
        before the dead zone."""
        dx = x_m - self.neutral_x_m
        dy = y_m - self.neutral_y_m
        nx = dx / (self.range_right_m if dx >= 0 else self.range_left_m)
        ny = dy / (self.range_forward_m if dy >= 0 else self.range_back_m)
        return min(1.0, max(-1.0, nx)), min(1.0, max(-1.0, ny))


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened: a bump, a cliff, a mode change, a dropped frame, a line departure.

    ``kind`` is a short dotted name (``base.bump``, ``base.mode_fell_to_passive``,
    ``safety.stop``, ``line.departure``...); ``detail`` free text for people.
    """

    t_s: float
    kind: str
    detail: str = ""
    source: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class EventKind:
    """Event kinds more than one component looks for (``Event.kind``), in one place.

    A device's events are ``<device>.<what>`` (``base.port_lost``, ``mat.reconnected``...).
    """

    SESSION_END = "session.end"
    OPERATOR_PHASE = "operator.phase"
    OPERATOR_CALIBRATED = "operator.calibrated"
    OPERATOR_MAT_STALE = "operator.mat_stale"
    OPERATOR_MAT_FRESH = "operator.mat_fresh"
    LINK_OPERATOR_ALIVE = "link.operator_alive"
    LINK_OPERATOR_LOST = "link.operator_lost"
    LINK_ROBOT_ALIVE = "link.robot_alive"
    LINK_ROBOT_LOST = "link.robot_lost"
    WORLD_COLLISION = "world.collision"
    SAFETY_ARMED = "safety.armed"
    SAFETY_STOP = "safety.stop"
    SAFETY_BUMP_STOP = "safety.bump_stop"
    SAFETY_BUMP_RELEASED = "safety.bump_released"
    LEASE_GRANTED = "lease.granted"  # the control lease (act/lease.py)
    LEASE_REFUSED = "lease.refused"
    LEASE_EXPIRED = "lease.expired"
    LEASE_TAKEN_OVER = "lease.taken_over"
    LEASE_RELEASED = "lease.released"
    WAYPOINT_MODE = "waypoint.mode"  # the drive mode changed: lean | waypoint (nodes/operator.py)
    WAYPOINT_SET = "waypoint.set"  # a gaze waypoint was set and a path planned (act/waypoint.py)
    WAYPOINT_REACHED = "waypoint.reached"
    WAYPOINT_CANCELLED = "waypoint.cancelled"  # a lean beyond the dead zone, STOP, or lean mode
    WAYPOINT_NO_PATH = "waypoint.no_path"  # the target could not be reached (detail: why)
    MODEL_LOADED = "model.loaded"  # the operator's model went into the parts (nodes/model_store.py)
    OPERATOR_CLUTCH = "operator.clutch"  # the rest/drive clutch changed (detail: rest | drive)
    DWELL = "ui.dwell"  # a display target activated by gaze dwell (ui/dwell.py; detail: the target)
    TARGET_CLICK = "ui.click"  # a display target clicked by the clinician (detail: the target)
    LOOK_AWAY = "ui.look_away"  # the operator looked away from the display while driving: a stop
    SLAM_RELOCALISED = "slam.relocalised"  # the robot found itself in a saved map (perceive/slam/relocalise.py)
    SLAM_RELOCALISATION_FAILED = "slam.relocalisation_failed"  # ... or did not: a new map goes on
    SLAM_PRIOR_SENT = "slam.prior_sent"  # the live operator sent its model's saved map to the robot
    COGNITION_NEW_PERCEPTION = "cognition.new_perception"  # the map's frame changed: a fresh perceptual GNG
    PORT_LOST = "port_lost"  # the <what> of a device whose port vanished
    SAFETY_PREFIX = "safety."

    @staticmethod
    def device_event(device: str, what: str) -> str:
        return f"{device}.{what}"

    @staticmethod
    def is_port_lost(kind: str, device: str | None = None) -> bool:
        """``base.port_lost`` is a port loss (of the base: ``device="base"``)."""
        dev, _, what = kind.partition(".")
        return what == EventKind.PORT_LOST and (device is None or dev == device)


@dataclass(frozen=True, slots=True)
class ControlRequest:
    """A request to the robot on topic ``control``: arm, disarm, or the control lease's ask for
    (``lease``) and hand back of (``release``) control (``act/lease.py``). ``t_s`` is on the
    *robot's* clock: the one sender that knows the clock offset stamps it.

    ``claim`` is the operator's secret claim on the lease (arm, lease, release); ``operator``
    (the name the robot shows as the holder), ``seq_base`` (the operator's sequence window) and
    ``takeover`` belong to a lease request. On the wire and in recordings it is the JSON object
    ``{"t_s", "request"[, "reason", "operator", "claim", "seq_base", "takeover"]}`` with only the
    fields that are set (``to_dict``; ``parse`` reads it back and checks each field's type; the
    lease checks their values)."""

    ARM: ClassVar[str] = "arm"
    DISARM: ClassVar[str] = "disarm"
    LEASE: ClassVar[str] = "lease"
    RELEASE: ClassVar[str] = "release"
    REQUESTS: ClassVar[tuple[str, ...]] = ("arm", "disarm", "lease", "release")

    t_s: float
    request: str  # ARM | DISARM | LEASE | RELEASE
    reason: str = ""
    operator: str = ""  # LEASE: the name shown while this operator holds control
    claim: str = ""  # ARM / LEASE / RELEASE: the operator's secret claim ("" = none)
    seq_base: int = 0  # LEASE: the first sequence number of the operator's window
    takeover: bool = False  # LEASE: take control from the current holder (the clinician's button)

    def __post_init__(self) -> None:
        if self.request not in self.REQUESTS:
            raise ValueError(f"control request must be one of {', '.join(self.REQUESTS)}, got {self.request!r}")

    @classmethod
    def arm(cls, t_s: float, claim: str = "") -> ControlRequest:
        return cls(t_s, cls.ARM, claim=claim)

    @classmethod
    def disarm(cls, t_s: float, reason: str) -> ControlRequest:
        return cls(t_s, cls.DISARM, reason)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"t_s": self.t_s, "request": self.request}
        for name, unset in (("reason", ""), ("operator", ""), ("claim", ""), ("seq_base", 0)):
            v = getattr(self, name)
            if v != unset:
                d[name] = v
        if self.request == self.LEASE:
            d["takeover"] = self.takeover
        return d

    @classmethod
    def parse(cls, msg: Any) -> ControlRequest | None:
        """A request from the bus (the object or its JSON form); None if it is not one (a field of
        the wrong type, a non-finite time, an unknown request)."""
        if isinstance(msg, ControlRequest):
            return msg
        if not isinstance(msg, dict):
            return None
        t, req = msg.get("t_s", 0.0), msg.get("request")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            return None
        if req not in cls.REQUESTS:
            return None
        reason = msg.get("reason", "")
        text = {k: msg.get(k, "") for k in ("operator", "claim")}
        seq_base, takeover = msg.get("seq_base", 0), msg.get("takeover", False)
        if not all(isinstance(v, str) for v in text.values()):
            return None
        if isinstance(seq_base, bool) or not isinstance(seq_base, int) or not isinstance(takeover, bool):
            return None
        reason = reason if isinstance(reason, str) else str(reason)
        return cls(float(t), str(req), reason, seq_base=seq_base, takeover=takeover, **text)


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2-D occupancy grid with ROS conventions (``nav_msgs/OccupancyGrid``).

    ``data``: (h, w) int8, 0 free / 100 occupied / -1 unknown (values in between are occupancy
    percentages), ``data[iy, ix]``, row 0 at the smallest y. ``resolution_m``: cell side (m).
    ``origin_xy``: world (x, y) in metres of the lower-left corner of cell (0, 0).
    """

    data: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float]

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.data.shape
        return int(h), int(w)

    def cell_centers_xy(self, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        """World (x, y) metres of the centres of cells ``(ix, iy)`` as an (n, 2) array."""
        x = self.origin_xy[0] + (np.asarray(ix, dtype=np.float64) + 0.5) * self.resolution_m
        y = self.origin_xy[1] + (np.asarray(iy, dtype=np.float64) + 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1)

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer (ix, iy) of world points (n, 2) metres; may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        cells: np.ndarray = np.floor((xy - np.asarray(self.origin_xy)) / self.resolution_m).astype(np.int64)
        return cells


@dataclass(frozen=True, slots=True)
class SlamMap:
    """The map SLAM has built so far (an :class:`OccupancyGrid`, in the map frame)."""

    t_s: float
    grid: OccupancyGrid


@dataclass(frozen=True, slots=True)
class SlamPrior:
    """A SLAM map saved by an earlier session (the operator's model), sent by the live operator to
    the robot so that it localises in it and continues mapping in its frame
    (``perceive/slam/mapfile.SavedMap.to_prior`` / ``from_prior``).

    ``logodds_zlib`` is the (``height``, ``width``) float32 log-odds grid, row 0 at the smallest y,
    little-endian, zlib-compressed and base64-encoded; ``origin_*`` is the world position of the
    lower-left corner of cell (0, 0); ``node_xy_m`` the flattened (x, y) positions of the
    trajectory nodes that built it; ``map_id`` names the map (a digest of its arrays), by which
    the robot's status acknowledges it. ``claim`` is the sender's secret control-lease claim
    (``act/lease.py``): the robot takes a map only from the operator holding the lease, and
    recordings keep its public tag only (``lease.redact``); ``t_s`` is in the robot's clock."""

    t_s: float
    map_id: str
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    width: int
    height: int
    logodds_zlib: str
    node_xy_m: tuple[float, ...] = ()
    claim: str = ""


@dataclass(frozen=True, slots=True)
class LeanPrediction:
    """What the cognitive platform expects the operator to lean (``learn/platform.py``).

    Leans are in the normalised frame of ``CenterOfGravity`` (-1..1); confidences in [0, 1),
    0 = nothing associated there.

    * ``nx``, ``ny``, ``confidence``: the lean the operator usually makes at the robot's current
      place, read from the perceptual -> action association *before* this step's lean is learned.
    * ``ahead_*``: the same at the place the robot will reach after the operator's measured
      reaction time ``reaction_s`` (extrapolated along its current speed and turn rate).
    * ``target_*``: the same at that distance along the arc toward the operator's attentional
      point (the last gaze fixation projected onto the floor); confidence 0 with no fixation.
    * ``prior_ahead_*``, ``prior_target_*``: the association alone (no activity term) at those two
      places, read from the model as the session *started* (what earlier sessions learnt; the
      live association forgets a place within about a second of driving over it): confidence 0
      in a first session.
    """

    nx: float
    ny: float
    confidence: float
    ahead_nx: float = 0.0
    ahead_ny: float = 0.0
    ahead_confidence: float = 0.0
    target_nx: float = 0.0
    target_ny: float = 0.0
    target_confidence: float = 0.0
    reaction_s: float = 0.0
    prior_ahead_nx: float = 0.0
    prior_ahead_ny: float = 0.0
    prior_ahead_confidence: float = 0.0
    prior_target_nx: float = 0.0
    prior_target_ny: float = 0.0
    prior_target_confidence: float = 0.0


@dataclass(frozen=True, slots=True)
class PerceptualGraph:
    """The perceptual GNG as the display and the waypoint planner use it (``cognition/graph``).

    ``nodes`` (n, 2) float64 metres and ``edges`` (m, 2) int64 row indices into ``nodes``, in the
    frame ``frame_id`` (``map``: the SLAM map's frame; ``world``: the simulated world's true
    frame); ``attention`` (k, 2) float64: the most recent attentional points (gaze fixations
    projected onto the floor, ``perceive/attention.py``), oldest first, same frame.
    """

    t_s: float
    frame_id: str
    nodes: np.ndarray  # (n, 2) float64
    edges: np.ndarray  # (m, 2) int64
    attention: np.ndarray  # (k, 2) float64
