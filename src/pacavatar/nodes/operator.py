"""The operator node: the patient's side (mattress, belt, calibration, equation (1), cognition).

It publishes pressure frames, centres of gravity, wheel commands and belt patterns, and takes the
robot's odometry (for the belt) and camera frames (for the display) from the bus. Cognition,
sensitivity control and the eye tracker plug in through the small protocols below
(:class:`Cognition`, :class:`Sensitivity`, :class:`GazeInput`); the null objects here make the
interface behave as plain equation (1).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from pacavatar.act.belt import BeltConfig, BeltController
from pacavatar.act.drive import DriveConfig, DriveMapper
from pacavatar.act.waypoint import WaypointConfig, WaypointDriver, wheel_pwm
from pacavatar.bus import keys
from pacavatar.devices.belt.base import Belt
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.msgs import (
    CenterOfGravity,
    Event,
    EventKind,
    GazeSample,
    Odometry,
    PerceptualGraph,
    Phase,
    Pose2D,
    SlamMap,
    WheelCommand,
)
from pacavatar.perceive.attention import display_to_floor
from pacavatar.perceive.camera_model import CameraModel
from pacavatar.perceive.freespace import FreeSpaceConfig, clearance_map
from pacavatar.perceive.pressure import CalibrationRecorder, CogEstimator, MatCalibration, OperatorCalibration

__all__ = [
    "Cognition",
    "GazeInput",
    "IdentitySensitivity",
    "LeanOutput",
    "NullCognition",
    "OperatorNode",
    "Sensitivity",
    "waypoint_driver",
]

Publish = Callable[[str, Any], None]

CALIBRATION_PHASES = Phase.CALIBRATION


class Cognition(Protocol):
    """The cognitive platform as the operator node uses it (``nodes/cognition.py``)."""

    def step(self, t_s: float, robot_xy: np.ndarray | None, cog_nxy: np.ndarray) -> Any: ...

    def prediction(self, state: Any) -> Any: ...  # the lean prediction for sensitivity control, or None


class LeanOutput(Protocol):
    """What sensitivity control makes of one lean sample."""

    nx: float
    ny: float
    gain: float
    dead_zone: float
    smoothing: float


class Sensitivity(Protocol):
    """Sensitivity control (``act/sensitivity.py``) as the operator node uses it."""

    @property
    def mode(self) -> str: ...

    def step(self, t_s: float, nx: float, ny: float, prediction: Any = None) -> LeanOutput: ...


class GazeInput(Protocol):
    """An eye tracker (or the mouse) watching the display (``devices/gaze``)."""

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    def read(self) -> list[GazeSample]: ...

    def events(self) -> list[Event]: ...


class NullCognition:
    """No cognitive platform: nothing learned, nothing predicted."""

    def step(self, t_s: float, robot_xy: np.ndarray | None, cog_nxy: np.ndarray) -> Any:
        return None

    def prediction(self, state: Any) -> Any:
        return None


class _Out:
    __slots__ = ("nx", "ny", "gain", "dead_zone", "smoothing")

    def __init__(self, nx: float, ny: float) -> None:
        self.nx, self.ny, self.gain, self.dead_zone, self.smoothing = nx, ny, 1.0, 0.0, 0.0


class IdentitySensitivity:
    """Sensitivity control off: the lean passes unchanged, gain 1."""

    mode = "off"

    def step(self, t_s: float, nx: float, ny: float, prediction: Any = None) -> _Out:
        return _Out(nx, ny)


WAYPOINT_FILL_HOLES_CELLS = 2
"""Specks of unseen floor up to about 5 cells (25 cm at 5 cm) across inside the free area do not block a path."""


def waypoint_driver(camera: CameraModel, config: WaypointConfig | None = None) -> WaypointDriver:
    """The waypoint mode with its percepts: targets through ``camera`` onto the floor, segments
    checked against the free space of ``perceive/freespace`` (the Create 2's footprint and margin)."""
    fs = FreeSpaceConfig()
    return WaypointDriver(
        lambda u, v: display_to_floor(u, v, camera),
        lambda g: clearance_map(g, fs, fill_holes_cells=WAYPOINT_FILL_HOLES_CELLS),
        fs.clearance_m,
        config,
    )


class OperatorNode:
    def __init__(
        self,
        mat: PressureMat,
        belt: Belt,
        publish: Publish,
        clock: Callable[[], float],
        drive: DriveConfig = DriveConfig(),
        belt_cfg: BeltConfig = BeltConfig(),
        cognition: Cognition | None = None,
        sensitivity: Sensitivity | None = None,
        settle_fraction: float = 0.45,
        gaze: GazeInput | None = None,
        camera_model: CameraModel | None = None,
        waypoint: WaypointConfig | None = None,
    ) -> None:
        self.mat = mat
        self.belt = belt
        self.publish = publish
        self.clock = clock
        self.cog = CogEstimator()
        self.mapper = DriveMapper(drive)
        self.belt_ctl = BeltController(belt_cfg)
        self.cognition: Cognition = cognition if cognition is not None else NullCognition()
        self.sensitivity: Sensitivity = sensitivity if sensitivity is not None else IdentitySensitivity()
        self.settle_fraction = settle_fraction
        self.gaze = gaze  # watching the display, or None
        self.phase = Phase.EMPTY
        self._phase_t0 = 0.0
        self._phase_len = 0.0
        self._calib = CalibrationRecorder()
        self.calibration: OperatorCalibration | None = None
        # The adaptive calibration (CalibrationScript): when set, each calibration-phase centre of
        # gravity goes to it instead of into the recorder, and it hands back the ones it chose
        # (record_phase). A loaded mattress zero (load_mat_zero) is kept when the empty phase is skipped.
        self.calibration_feed: Callable[[CenterOfGravity], None] | None = None
        self._zero_loaded = False
        self.last_cog: CenterOfGravity | None = None
        self.last_odom: Odometry | None = None
        self._v = 0.0
        self._w = 0.0
        self.robot_xy: np.ndarray | None = None
        self.clutch_drive = True  # the rest/drive clutch (set_clutch): in rest, leaning commands zero
        # the waypoint mode (act/waypoint.py): the camera model projects the display's targets
        self.camera_model = camera_model if camera_model is not None else CameraModel()
        self.waypoint = waypoint_driver(self.camera_model, waypoint)

    def connect(self) -> None:
        self.mat.connect()
        self.belt.connect()
        if self.gaze is not None:
            self.gaze.connect()

    def disconnect(self) -> None:
        if self.gaze is not None:
            self.gaze.disconnect()
        self.belt.disconnect()
        self.mat.disconnect()

    # -- calibration ------------------------------------------------------------------------------
    def begin_phase(self, phase: str, duration_s: float) -> None:
        """Start a calibration phase (or ``drive``), as the display would instruct the operator."""
        t = self.clock()
        if phase == Phase.DRIVE and self.calibration is None:
            self._finish_calibration(t)
        if phase == Phase.NEUTRAL and self.phase == Phase.EMPTY and not self._zero_loaded:
            # Leaving the empty phase: the zero offsets are known now.
            self.cog.set_mat_calibration(self._calib.mat_calibration())
        self.phase = phase
        self._phase_t0 = t
        self._phase_len = duration_s
        self.publish(
            keys.EVENTS,
            Event(
                t_s=t,
                kind=EventKind.OPERATOR_PHASE,
                detail=phase,
                source="operator",
                data={"duration_s": float(duration_s)},
            ),
        )

    def load_mat_zero(self, mat: MatCalibration) -> None:
        """Use a saved empty-mattress zero (the calibration then skips the empty phase)."""
        self.cog.set_mat_calibration(mat)
        self._zero_loaded = True

    def record_phase(self, phase: str, xy: np.ndarray) -> None:
        """The centres of gravity ``(n, 2)`` (x, y metres) that calibrate ``phase``, chosen by the
        adaptive calibration script (``calibration_feed``)."""
        for x, y in np.asarray(xy, dtype=np.float64).reshape(-1, 2):
            self._calib.add(phase, float(x), float(y))

    def load_calibration(self, mat: MatCalibration, operator: OperatorCalibration) -> None:
        """Use a saved calibration (a returning operator) instead of running the calibration."""
        self.cog.set_mat_calibration(mat)
        self.calibration = operator
        self.cog.operator = operator

    def _finish_calibration(self, t: float) -> None:
        self.calibration = self._calib.finish()
        self.cog.operator = self.calibration
        c = self.calibration
        self.publish(
            keys.EVENTS,
            Event(
                t_s=t,
                kind=EventKind.OPERATOR_CALIBRATED,
                detail=(
                    f"neutral ({c.neutral_x_m * 100:.1f}, {c.neutral_y_m * 100:.1f}) cm; range R/L/F/B "
                    f"{c.range_right_m * 100:.1f}/{c.range_left_m * 100:.1f}/"
                    f"{c.range_forward_m * 100:.1f}/{c.range_back_m * 100:.1f} cm; "
                    f"dead zone {c.dead_zone:.2f}"
                ),
                source="operator",
                data=dataclasses.asdict(c),
            ),
        )

    # -- the rest/drive clutch (dwell: the display's clutch target) ---------------------------------
    def set_clutch(self, drive: bool) -> None:
        """Rest (False): leaning commands zero while the robot stays armed, so the patient can move
        on the mattress without driving; drive (True, the default): equation (1) as before. Call
        from the bus's thread."""
        drive = bool(drive)
        if drive == self.clutch_drive:
            return
        self.clutch_drive = drive
        self.publish(
            keys.EVENTS,
            Event(
                t_s=self.clock(), kind=EventKind.OPERATOR_CLUTCH, detail="drive" if drive else "rest", source="operator"
            ),
        )

    # -- end of the clutch -----------------------------------------------------------------------

    # -- bus inputs -------------------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any) -> None:
        if topic == keys.BASE_ODOM and isinstance(msg, Odometry):
            # The odometry already carries the base's speed and turn rate (averaged over 100 ms
            # by the encoder odometry); the belt shows those.
            self.last_odom = msg
            self._v = msg.v_mps
            self._w = msg.omega_radps
        elif topic == keys.ROBOT_ASSIST and isinstance(msg, dict):
            self.belt_ctl.obstacle(msg.get("bearing_deg"), msg.get("clearance_m"), float(msg.get("t_s", self.clock())))
        else:
            self._waypoint_input(topic, msg)

    # -- the waypoint mode (mapnav: interface 4 of the coordination; the substance is act/waypoint.py) --
    waypoint_topics = (keys.SLAM_MAP, keys.SLAM_POSE, keys.COGNITION_GRAPH, keys.EVENTS)
    """What the waypoint mode takes from the bus: the map, the robot's place, the GNG, the stops."""

    def _waypoint_input(self, topic: str, msg: Any) -> None:
        wp = self.waypoint
        if topic == keys.SLAM_POSE and isinstance(msg, Pose2D):
            wp.observe_pose(msg.t_s, msg.x_m, msg.y_m, msg.theta_rad)
        elif topic == keys.SLAM_MAP and isinstance(msg, SlamMap):
            wp.observe_map(msg.grid)
        elif topic == keys.COGNITION_GRAPH and isinstance(msg, PerceptualGraph):
            wp.observe_graph(msg.frame_id, msg.nodes, msg.edges)
        elif topic == keys.EVENTS and isinstance(msg, Event) and msg.kind == EventKind.SAFETY_STOP and wp.active:
            wp.cancel(self.clock(), f"STOP: {msg.detail}" if msg.detail else "STOP")
            self._publish_waypoint()

    def set_mode(self, mode: str) -> None:
        """``lean`` (the default: equation (1)) or ``waypoint`` (the robot drives itself to the
        targets ``set_waypoint`` gives; a lean beyond the dead zone or STOP returns to lean).
        Call from the bus's thread; ValueError for another mode."""
        self.waypoint.set_mode(self.clock(), mode)
        self._publish_waypoint()

    def set_waypoint(self, u: float, v: float) -> bool:
        """A target on the floor at normalised camera image point ``(u, v)`` (0..1 from the
        top-left): projected into the map and planned (``waypoint.set``, or ``waypoint.no_path``
        with the reason); switches to the waypoint mode. Only while driving. True if planned."""
        t = self.clock()
        if self.phase != Phase.DRIVE:
            ev = Event(t_s=t, kind=EventKind.WAYPOINT_NO_PATH, detail="not driving yet", source="operator")
            self.publish(keys.EVENTS, ev)
            return False
        ok = self.waypoint.set_waypoint(t, float(u), float(v))
        self._publish_waypoint()
        return ok

    def _publish_waypoint(self) -> None:
        events, states = self.waypoint.drain()
        for ev in events:
            self.publish(keys.EVENTS, ev)
        for st in states:
            self.publish(keys.OPERATOR_WAYPOINT, st)

    def _waypoint_command(self, t: float, cog: CenterOfGravity) -> WheelCommand | None:
        """The wheel command in the waypoint mode, or None to drive by the lean (lean mode, or a
        lean that has just cancelled the waypoint mode). The robot's obstacle assistance still
        filters what is sent. The cognitive platform does not learn the leans of this mode."""
        wp = self.waypoint
        if wp.mode != "waypoint":
            return None
        cancelled = wp.lean(t, cog.nx, cog.ny)
        vw = None if cancelled else wp.step(t)
        self._publish_waypoint()
        if cancelled:
            return None
        if vw is None:
            return self.mapper.stop(t)  # waypoint mode, no target: stand still (still armed)
        p_r, p_l = wheel_pwm(vw[0], vw[1], self.mapper.config.max_pwm, wp.config.wheel_base_m)
        nx, ny = self.mapper.invert(p_r, p_l)
        return self.mapper.command(t, nx, ny)

    # -- ticks ------------------------------------------------------------------------------------
    def tick_mat(self) -> None:
        t = self.clock()
        for frame in self.mat.read():
            self.publish(keys.MAT_PRESSURE, frame)
            if self.phase == Phase.EMPTY:
                self._calib.add_empty(frame.counts)
                continue
            cog = self.cog.estimate(frame)
            self.last_cog = cog
            self.publish(keys.OPERATOR_COG, cog)
            if self.phase in CALIBRATION_PHASES and self.calibration_feed is not None:
                self.calibration_feed(cog)
            elif (
                self.phase in CALIBRATION_PHASES
                and cog.valid
                and (t - self._phase_t0) >= self.settle_fraction * self._phase_len
            ):
                self._calib.add(self.phase, cog.x_m, cog.y_m)
        for ev in self.mat.events():
            self.publish(keys.EVENTS, ev)

    def tick_control(self) -> None:
        """Equation (1) through sensitivity control -> a WheelCommand; the belt (50 Hz)."""
        t = self.clock()
        cog = self.last_cog
        if self.phase == Phase.DRIVE:
            if cog is None or not cog.valid:
                cmd = self.mapper.stop(t)  # nobody on the mattress: ask for a stop
            elif not self.clutch_drive:
                cmd = self.mapper.stop(t)  # the clutch in rest: leaning does nothing
            elif (wcmd := self._waypoint_command(t, cog)) is not None:
                cmd = wcmd
            else:
                state = self.cognition.step(t, self.robot_xy, np.array([cog.nx, cog.ny]))
                out = self.sensitivity.step(t, cog.nx, cog.ny, self.cognition.prediction(state))
                sens = {"t_s": t, "gain": out.gain, "dead_zone": out.dead_zone, "smoothing": out.smoothing}
                self.publish(keys.OPERATOR_SENSITIVITY, {**sens, "mode": self.sensitivity.mode})
                cmd = self.mapper.command(t, out.nx, out.ny, out.gain)
            self.publish(keys.BASE_CMD, cmd)
        if self.gaze is not None:
            for g in self.gaze.read():
                self.publish(keys.OPERATOR_GAZE, g)
            for ev in self.gaze.events():
                self.publish(keys.EVENTS, ev)
        pattern = self.belt_ctl.update(t, self._v, self._w)
        if pattern is not None:
            sent = self.belt.send(pattern)
            self.publish(keys.BELT_PATTERN, sent)
        for ev in self.belt.events():
            self.publish(keys.EVENTS, ev)
