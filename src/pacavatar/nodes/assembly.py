"""The assembly: from one configuration, the robot side and the operator side of the avatar.

Everything that wires the cycle is built here, once, and both schedulers run what it builds:

* the **lockstep session** (``nodes/session.py``) builds both sides on one in-process bus and
  steps them on a simulated clock (a seed gives the same recording byte for byte);
* the **live programs** (``nodes/live/``) each build one side on Zenoh and step it on the wall
  clock (``pacavatar robot`` the robot side, ``pacavatar operator`` the operator side).

A side is its node (``RobotNode`` / ``OperatorNode``), the devices it drives (built from
``kind:URL`` specs through the registries of ``nodes/devices.py``), and, in simulation, what stands
behind them: the simulated world behind the robot's devices, the simulated patient behind the
mattress (who watches the camera frames on the display and steers from them). The operator side
also carries the calibration script (:class:`CalibrationScript`, one object for every scheduler)
and the cognitive platform (``CognitionNode``), fed from the bus with the robot's SLAM map and
pose wherever the robot runs. The operator's model (``nodes/model_store.py``) goes in here too, for
both schedulers: ``load_operator_model`` before the sides are built (the cognition node is built
on the saved platform), ``apply_operator_model`` after, ``save_operator_model`` at the end.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.clock import SimClock
from pacavatar.config import ConfigError, SessionConfig, SystemConfig
from pacavatar.msgs import CameraFrame, CenterOfGravity, Event, EventKind, Phase
from pacavatar.nodes import devices as dev
from pacavatar.nodes.operator import OperatorNode
from pacavatar.nodes.robot import RobotNode
from pacavatar.perceive.steady import LEAN_DIRECTIONS, SteadyHold, SteadyHoldConfig

__all__ = [
    "CalibrationScript",
    "CogGate",
    "MIN_PHASE_SAMPLES",
    "OperatorSide",
    "PersonAtDisplay",
    "RobotSide",
    "ScriptStep",
    "apply_operator_model",
    "build_operator",
    "build_robot",
    "load_operator_model",
    "make_patient",
    "make_world",
    "save_operator_model",
]

Publish = Callable[[str, Any], None]
Handler = Callable[[str, Any], None]

SETTLE_S = 1.0
"""Between the last lean and driving the operator returns to neutral for this long."""


# -- the calibration script -----------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ScriptStep:
    t_s: float
    phase: str  # a Phase constant
    duration_s: float


MIN_PHASE_SAMPLES = 5
"""A posture phase ends (by a steady hold, "next" or its timeout) only with at least this many
centres of gravity (``CalibrationRecorder.finish`` needs them); a timeout without them repeats it."""

POSTURES = (Phase.NEUTRAL, *Phase.LEANS)


class CalibrationScript:
    """The paper's session script (section IV): empty mattress, neutral posture, leaning as far as
    comfortable forward, back, left and right, a second of settling, then driving. Each lean is
    held ``session.calib_lean_holds`` times (default 2), in rounds of the four leans, each round
    after the first starting with the neutral posture again: one hold of a posture is a single
    moment of the operator's slow postural sway, and the range of motion the clinic estimates
    (``clinic/assessment.py``) averages the holds. The operator's own calibration
    (``CalibrationRecorder``) takes each posture's samples from all its holds.

    ``due(now_s)`` hands out the steps whose time has come, each once. Two kinds:

    * **timed** (the lockstep session's default; a seed's recording stays the same): each phase
      lasts its time (``calib_*_s``); the operator node picks each phase's samples itself.
    * **adaptive** (``session.calib_script = "adaptive"``, the live operator's default): a posture
      phase ends as soon as the operator has held it steady (``perceive/steady.py``, fed with
      :meth:`observe` through the operator node's ``calibration_feed``), or on :meth:`request_next`
      (the display's "ready/next"), at the latest after ``calib_timeout_s``. The samples that
      calibrate are chosen here: the held ones; after "next" or a timeout the last
      ``1 - settle_fraction`` of the phase (as the timed script does). A timeout with fewer than
      ``MIN_PHASE_SAMPLES`` (nobody on the mattress) repeats the phase. ``take_picked()`` hands
      the chosen samples to the node (``OperatorSide.advance_script``).

    :meth:`request_next` ends the current posture phase now in both kinds (the later steps move
    earlier). ``ended_by`` lists how each phase ended: ``hold``, ``next``, ``timeout``, ``repeat``
    or ``time`` (a timed phase).
    """

    NEXT_AFTER_SETTLE_S = 0.3
    """"Next" ends a phase only once it has been sampled this long (see ``request_next``)."""

    def __init__(
        self,
        steps: tuple[ScriptStep, ...],
        *,
        steady: SteadyHoldConfig | None = None,
        settle_fraction: float = 0.45,
    ) -> None:
        self._steps = list(steps)
        self._i = 0
        self.steady = steady
        self.settle_fraction = settle_fraction
        self._hold = None if steady is None else SteadyHold(steady)
        self._current: ScriptStep | None = None
        self._ended = False  # the current phase has ended, its successor is not handed out yet
        self._samples: list[tuple[float, float, float]] = []  # (t, x, y): valid CoGs of the current phase
        self._picked: list[tuple[str, np.ndarray]] = []
        self._neutral_xy = (0.0, 0.0)
        self.ended_by: list[tuple[str, str]] = []

    @property
    def steps(self) -> tuple[ScriptStep, ...]:
        return tuple(self._steps)

    @property
    def adaptive(self) -> bool:
        return self.steady is not None

    @classmethod
    def for_session(
        cls,
        sc: SessionConfig,
        t0_s: float = 0.0,
        end_s: float | None = None,
        *,
        skip_empty: bool = False,
        steady: SteadyHoldConfig | None = None,
    ) -> CalibrationScript:
        """The script of ``sc`` starting at ``t0_s``; driving lasts until ``end_s`` (default: the
        session's end, ``sc.duration_s``; ``math.inf`` for a live program). ``skip_empty``: the
        empty mattress's zero is known (a saved one). ``steady``: the adaptive script's holds
        (default ``SteadyHoldConfig()``); ``sc.calib_script`` says which kind."""
        adaptive = sc.calib_script == "adaptive"
        neutral_s = sc.calib_timeout_s if adaptive else sc.calib_neutral_s
        lean_s = sc.calib_timeout_s if adaptive else sc.calib_lean_s
        t = t0_s
        steps = []
        if not skip_empty:
            steps.append(ScriptStep(t, Phase.EMPTY, sc.calib_empty_s))
            t += sc.calib_empty_s
        steps.append(ScriptStep(t, Phase.NEUTRAL, neutral_s))
        t += neutral_s
        for k in range(sc.calib_lean_holds):  # each lean held calib_lean_holds times, in rounds
            if k > 0:  # sit relaxed again between the rounds: the neutral posture, held twice too
                steps.append(ScriptStep(t, Phase.NEUTRAL, neutral_s))
                t += neutral_s
            for phase in Phase.LEANS:
                steps.append(ScriptStep(t, phase, lean_s))
                t += lean_s
        steps.append(ScriptStep(t, Phase.SETTLE, SETTLE_S))
        t += SETTLE_S
        end = sc.duration_s if end_s is None else end_s
        steps.append(ScriptStep(t, Phase.DRIVE, end - t))
        if not adaptive:
            return cls(tuple(steps), settle_fraction=sc.calib_settle_fraction)
        return cls(tuple(steps), steady=steady or SteadyHoldConfig(), settle_fraction=sc.calib_settle_fraction)

    @classmethod
    def drive_only(cls, t0_s: float) -> CalibrationScript:
        """A returning operator with a saved calibration: straight to driving."""
        return cls((ScriptStep(t0_s, Phase.DRIVE, math.inf),))

    def due(self, now_s: float) -> list[ScriptStep]:
        out: list[ScriptStep] = []
        while self._i < len(self._steps) and self._steps[self._i].t_s <= now_s + 1e-9:
            step = self._steps[self._i]
            cur = self._current
            if cur is not None and not self._ended and cur.phase in POSTURES:
                if self.adaptive and len(self._samples) < MIN_PHASE_SAMPLES:
                    self.ended_by.append((cur.phase, "repeat"))
                    self._repeat(step.t_s, cur)
                    step = self._steps[self._i]
                elif self.adaptive:
                    self._end(step.t_s, "timeout", self._tail(step.t_s))
                else:
                    self.ended_by.append((cur.phase, "time"))
            self._i += 1
            self._begin(step)
            out.append(step)
        return out

    def observe(self, cog: CenterOfGravity) -> None:
        """A centre of gravity during a posture phase (the adaptive script's input)."""
        cur = self._current
        if cur is None or self._ended or cur.phase not in POSTURES:
            return
        if cog.valid:
            self._samples.append((cog.t_s, cog.x_m, cog.y_m))
        if self._hold is not None and self._hold.add(cog.t_s, cog.x_m, cog.y_m, cog.valid):
            self._end(cog.t_s, "hold", self._hold.window())

    def request_next(self, now_s: float) -> bool:
        """End the current calibration phase now ("ready/next" on the display): the later steps
        move earlier by the time saved, driving still ends when it would have. True if a phase
        ended; False before the first step, while settling or driving, and before the phase has
        something to calibrate from: ``NEXT_AFTER_SETTLE_S`` of the empty mattress; of a timed
        posture phase that long after the node starts sampling it (``settle_fraction`` of it);
        ``MIN_PHASE_SAMPLES`` centres of gravity of an adaptive one."""
        cur = self._current
        if cur is None or self._ended or cur.phase not in Phase.CALIBRATION or self._i >= len(self._steps):
            return False
        if self._steps[self._i].t_s <= now_s:
            return False  # the next step is due anyway
        if cur.phase == Phase.EMPTY or not self.adaptive:
            settle = 0.0 if cur.phase == Phase.EMPTY else self.settle_fraction * cur.duration_s
            if now_s - cur.t_s < settle + self.NEXT_AFTER_SETTLE_S:
                return False
            self.ended_by.append((cur.phase, "next"))
            self._ended = True
            self._shift_to(now_s)
            return True
        if len(self._samples) < MIN_PHASE_SAMPLES:
            return False
        self._end(now_s, "next", self._tail(now_s))
        return True

    def hold_progress(self) -> float | None:
        """The adaptive script's steady hold in the current posture phase, 0..1 (the display's
        progress bar: the phase ends on the hold, not on a timer); None for the timed script and
        outside posture phases."""
        cur = self._current
        if self._hold is None or cur is None or cur.phase not in POSTURES:
            return None
        return 1.0 if self._ended else self._hold.progress()

    def take_picked(self) -> list[tuple[str, np.ndarray]]:
        """The samples chosen for the calibration of each phase ended since the last call,
        ``[(phase, (n, 2) x/y metres)]`` (adaptive script; the timed one has none)."""
        out, self._picked = self._picked, []
        return out

    def durations(self) -> tuple[tuple[str, float], ...]:
        """How long each phase the display shows lasts (settling belongs to no phase)."""
        return tuple((s.phase, max(0.0, s.duration_s)) for s in self._steps if s.phase != Phase.SETTLE)

    @property
    def calibration_s(self) -> float:
        """From the script's start until driving."""
        return self._steps[-1].t_s - self._steps[0].t_s

    # -- the adaptive script's bookkeeping ---------------------------------------------------------
    def _begin(self, step: ScriptStep) -> None:
        self._current = step
        self._ended = False
        self._samples = []
        if self._hold is not None:
            direction = LEAN_DIRECTIONS.get(step.phase)
            self._hold.reset(direction, self._neutral_xy)

    def _tail(self, t_end: float) -> np.ndarray:
        """The phase's samples after its first ``settle_fraction`` (at least the last few)."""
        assert self._current is not None
        t0 = self._current.t_s
        xy = np.asarray(self._samples, dtype=np.float64).reshape(-1, 3)
        keep = xy[xy[:, 0] >= t0 + self.settle_fraction * (t_end - t0)]
        if len(keep) < MIN_PHASE_SAMPLES:
            keep = xy[-MIN_PHASE_SAMPLES:]
        return keep[:, 1:]

    def _end(self, t_s: float, how: str, xy: np.ndarray) -> None:
        assert self._current is not None
        phase = self._current.phase
        self._picked.append((phase, xy))
        if phase == Phase.NEUTRAL and len(xy):
            self._neutral_xy = (float(np.median(xy[:, 0])), float(np.median(xy[:, 1])))
        self.ended_by.append((phase, how))
        self._ended = True
        self._shift_to(t_s)

    def _shift_to(self, t_s: float) -> None:
        """The current phase ends at ``t_s``: the next step starts then (earlier than planned), the
        later ones with it; driving still ends when it would have."""
        if self._i >= len(self._steps):
            return
        delta = self._steps[self._i].t_s - t_s
        if delta <= 0:
            return
        cur = self._steps[self._i - 1]
        self._current = self._steps[self._i - 1] = ScriptStep(cur.t_s, cur.phase, t_s - cur.t_s)
        for j in range(self._i, len(self._steps)):
            s = self._steps[j]
            d = s.duration_s + delta if j == len(self._steps) - 1 and s.phase == Phase.DRIVE else s.duration_s
            self._steps[j] = ScriptStep(s.t_s - delta, s.phase, d)

    def _repeat(self, t_s: float, cur: ScriptStep) -> None:
        """Run ``cur`` again from ``t_s`` (it timed out without enough samples); the later steps
        wait for it."""
        self._steps.insert(self._i, ScriptStep(t_s, cur.phase, cur.duration_s))
        for j in range(self._i + 1, len(self._steps)):
            s = self._steps[j]
            d = s.duration_s - cur.duration_s if j == len(self._steps) - 1 and s.phase == Phase.DRIVE else s.duration_s
            self._steps[j] = ScriptStep(s.t_s + cur.duration_s, s.phase, d)


# -- what stands behind the devices in simulation -------------------------------------------------
def make_world(cfg: SystemConfig) -> Any:
    from pacavatar.world.scenario import load_scenario
    from pacavatar.world.world import World

    sc = cfg.session
    return World(load_scenario(sc.scenario or None), seed=sc.seed, repeat=sc.repeat)


def make_patient(cfg: SystemConfig) -> Any:
    """The simulated patient of ``cfg.session.profile``, who knows what equation (1) does."""
    from pacavatar.world.patient import Patient, load_profile

    d = cfg.drive
    # What the person learns of equation (1): speed per unit lean and turn rate per unit lean,
    # from the Create 2's 255 PWM ~ 0.5 m/s and its 0.235 m wheel base.
    v_per = d.alpha_pwm / 255.0 * 0.5
    w_per = 2.0 * d.turn_scale * d.alpha_pwm / 255.0 * 0.5 / 0.235
    sc = cfg.session
    return Patient(
        load_profile(sc.profile), seed=sc.seed, repeat=sc.repeat, speed_per_lean_mps=v_per, turn_per_lean_radps=w_per
    )


class PersonAtDisplay:
    """The simulated patient in front of the display: sees each camera frame (red-line detection,
    the same code that scores line tracing from a real webcam), steers from what it saw, and looks
    at the line ahead (the simulated eye tracker's target)."""

    def __init__(self, patient: Any, camera_model: Any, line_cfg: Any, publish: Publish) -> None:
        from pacavatar.perceive.line import LineDetector

        self.patient = patient
        self.camera_model = camera_model
        self.detector = LineDetector(camera_model, line_cfg)
        self.publish = publish
        self.undecodable = 0
        # id(frame) -> (frame, its LineObservation): detected where the frame was made (``prepare``)
        self._tracked: dict[int, tuple[CameraFrame, Any]] = {}
        self.tracked_ahead = 0

    def prepare(self, frame: CameraFrame) -> None:
        """The line detection of ``frame`` (a pure function of its image and time), done where the
        frame is made: the pipelined camera's thread (``PipelinedCamera(on_made=...)``), so that the
        numba tracking runs on the second core and the fit's Python and LAPACK call leave the main
        thread; ``on_message`` then takes the observation instead of detecting again."""
        if frame.rgb is None:
            return
        try:
            obs = self.detector.detect(frame.rgb, frame.t_s)
        except Exception:  # noqa: BLE001 - on_message detects it again and meets the error there
            return
        for old in list(self._tracked)[:-3]:  # frames never handed out (at most one in flight)
            self._tracked.pop(old, None)
        self._tracked[id(frame)] = (frame, obs)

    def on_message(self, topic: str, frame: Any) -> None:
        if not isinstance(frame, CameraFrame):
            return
        rgb = frame.rgb
        if rgb is None and frame.jpeg is not None:
            import simplejpeg

            try:
                rgb = simplejpeg.decode_jpeg(frame.jpeg, colorspace="RGB")
            except ValueError:
                self.undecodable += 1
                return
        if rgb is None:
            return
        ahead = self._tracked.pop(id(frame), None)
        if ahead is not None and ahead[0] is frame:
            self.tracked_ahead += 1
            obs = ahead[1]
        else:
            obs = self.detector.detect(rgb, frame.t_s)
        self.patient.see(obs)
        self.publish(
            keys.LINE_OBSERVATION,
            {
                "t_s": frame.t_s,
                "visible": obs.visible,
                "lateral_m": obs.lateral_m if obs.visible else None,
                "heading_rad": obs.heading_rad if obs.visible else None,
            },
        )

    def gaze_target(self, t_s: float) -> tuple[float, float] | None:
        """Where on the display the person wants to look: the line ahead, as they last saw it."""
        obs = self.patient.last_observation
        if obs is None or not obs.visible:
            return None
        d = np.hypot(obs.points_ground[:, 0], obs.points_ground[:, 1])
        i = int(np.argmin(np.abs(d - self.patient.params.lookahead_m)))
        cm = self.camera_model.config
        u, v = obs.points_px[i]
        return float(u) / cm.width_px, float(v) / cm.height_px


# -- the two sides --------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class RobotDevices:
    """Specs of the robot's devices: ``kind`` or ``kind:URL`` (``nodes/devices.py``); lidar and
    camera may be ``none``."""

    base: str = "emulated"
    lidar: str = "emulated"
    camera: str = "sim"


@dataclass(frozen=True, slots=True)
class OperatorDevices:
    mat: str = "emulated"
    belt: str = "emulated"
    gaze: str = "sim"  # the eye tracker watching the display (nodes/devices.py GAZES), or "none"


@dataclass
class RobotSide:
    node: RobotNode
    devices: dev.DeviceContext
    world: Any = None  # the simulated world behind the devices, or None on real hardware

    def inputs(self) -> list[tuple[str, Handler]]:
        """What this side takes from the bus."""
        return [(keys.BASE_CMD, self.node.on_message), (keys.CONTROL, self.node.on_message)]


def _both(first: Handler, second: Handler) -> Handler:
    """One handler calling two, in order (the second even if the first raises)."""

    def handler(topic: str, msg: Any) -> None:
        try:
            first(topic, msg)
        finally:
            second(topic, msg)

    return handler


class CogGate:
    """The cognition's bus input, with the 100 Hz ``operator/cog`` let through only while an
    instruction other than drive shows (from an ``operator.phase`` event of another phase to the
    next drive phase): the cognition uses the centre of gravity for the calibration's response
    time alone (``learn/reaction.py``; ``CognitionNode.on_message`` drops it otherwise, so what it
    learns is the same). Every other topic goes through as it comes. Both schedulers deliver
    through it: the lockstep session's bus and the live operator's own messages (which would
    otherwise queue ~100 samples a second to the cognition thread, to be dropped there)."""

    __slots__ = ("_to", "calibrating", "passed", "held")

    def __init__(self, handler: Handler) -> None:
        self._to = handler
        self.calibrating = False  # no instruction yet: nobody listens to the centre of gravity
        self.passed = 0  # centres of gravity delivered
        self.held = 0  # and not (while driving)

    def __call__(self, topic: str, msg: Any) -> None:
        if topic == keys.OPERATOR_COG:
            if self.calibrating:
                self.passed += 1
                self._to(topic, msg)
            else:
                self.held += 1
            return
        if topic == keys.EVENTS and isinstance(msg, Event) and msg.kind == "operator.phase":
            self.calibrating = msg.detail != Phase.DRIVE
        self._to(topic, msg)


@dataclass
class OperatorSide:
    node: OperatorNode
    devices: dev.DeviceContext
    script: CalibrationScript
    patient: Any = None  # the simulated patient behind the mattress, or None
    person: PersonAtDisplay | None = None
    cognition: Any = None  # the CognitionNode, or None

    def __post_init__(self) -> None:
        # what the cognition hears from the bus, through the gate of operator/cog (CogGate), or None
        self.cognition_input: CogGate | None = (
            CogGate(self.cognition.on_message)
            if self.cognition is not None and hasattr(self.cognition, "on_message")
            else None
        )

    def inputs(self) -> list[tuple[str, Handler]]:
        """What this side takes from the bus."""
        out: list[tuple[str, Handler]] = [
            (keys.BASE_ODOM, self.node.on_message),
            (keys.ROBOT_ASSIST, self.node.on_message),
        ]
        if self.person is not None:
            out.append((keys.CAMERA_IMAGE, self.person.on_message))
        if self.cognition_input is not None:
            topics = getattr(self.cognition, "topics", (keys.SLAM_MAP, keys.SLAM_POSE, keys.WORLD_POSE))
            out += [(t, self.cognition_input) for t in topics]
        return self._waypoint_inputs(out)

    def _waypoint_inputs(self, out: list[tuple[str, Handler]]) -> list[tuple[str, Handler]]:
        """The waypoint mode's topics for the node (mapnav), one handler per topic (a runner may
        key them by topic): where a topic has one already, both are called, that one first."""
        for topic in self.node.waypoint_topics:
            i = next((k for k, (t, _h) in enumerate(out) if t == topic), None)
            if i is None:
                out.append((topic, self.node.on_message))
            else:
                out[i] = (topic, _both(out[i][1], self.node.on_message))
        return out

    def advance_script(self, now_s: float) -> list[ScriptStep]:
        """Start the phases due by ``now_s`` (the display's instructions); returns them. An
        adaptive script takes the node's centres of gravity and hands back the samples it chose
        for each phase before the next begins; its settling is a phase of the node too (an
        ``operator.phase`` event), so whoever reads the cues sees where the last lean ended."""
        script = self.script
        self.node.calibration_feed = script.observe if script.adaptive else None
        done: list[ScriptStep] = []
        for step in script.due(now_s):
            for phase, xy in script.take_picked():
                self.node.record_phase(phase, xy)
            if self.patient is not None:
                self.patient.instruct(Phase.NEUTRAL if step.phase == Phase.SETTLE else step.phase)
            if step.phase == Phase.SETTLE:
                if script.adaptive:  # the cue that ends the last lean, which ended before its timeout
                    self.node.begin_phase(step.phase, step.duration_s)
                continue
            self.node.begin_phase(step.phase, step.duration_s)
            if step.phase == Phase.DRIVE and self.patient is not None and self.node.calibration is not None:
                self.patient.learn_interface(self.node.calibration.dead_zone)
            done.append(step)
        return done


def build_robot(
    cfg: SystemConfig,
    clock: SimClock,
    publish: Publish,
    specs: RobotDevices = RobotDevices(),
    world: Any = None,
    *,
    guardian: bool = False,
) -> RobotSide:
    """The robot side: base, lidar and camera from their specs, SLAM if ``cfg.session.run_slam``,
    the robot node with its safety layer. A simulated device needs ``world``; it is made from the
    config when one is needed and none is given. ``guardian``: a ``create2`` base is driven
    through the base guardian process (``DeviceContext.guardian``)."""
    simulated = any(dev.parse_spec(s)[0] in ("sim", "emulated") for s in (specs.base, specs.lidar, specs.camera))
    if world is None and simulated:
        world = make_world(cfg)
    ctx = dev.DeviceContext(clock=clock, config=cfg, world=world, guardian=guardian)
    base = dev.create(dev.BASES, specs.base, ctx, "base")
    lidar = None if specs.lidar == "none" else dev.create(dev.LIDARS, specs.lidar, ctx, "lidar")
    camera = None if specs.camera == "none" else dev.create(dev.CAMERAS, specs.camera, ctx, "camera")
    slam = None
    if cfg.session.run_slam and lidar is not None:
        from pacavatar.perceive.slam.slam import Slam

        slam = Slam(cfg.slam)
    node = RobotNode(base, lidar, camera, publish, clock.now, cfg.safety, slam=slam, assist=cfg.assist)
    return RobotSide(node=node, devices=ctx, world=world)


def make_cognition(
    cfg: SystemConfig,
    world: Any = None,
    snapshot_times_s: tuple[float, ...] = (),
    platform: Any = None,
    publish: Publish | None = None,
) -> Any:
    """The cognitive platform on the bus: it learns the map from the robot's SLAM map and pose
    (or, ``cognition_map = "world"``, the simulated world's true map). ``platform``: a saved
    ``CognitivePlatform`` (an operator's model) to go on learning on; a new one when None."""
    from pacavatar.nodes.cognition import CognitionNode

    sc = cfg.session
    if sc.cognition_map == "world" and world is None:
        raise ConfigError("session.cognition_map = 'world' needs the simulated world on this side: use 'slam'")
    return CognitionNode(
        cfg.cognition,
        seed=sc.seed,
        map_source=sc.cognition_map,
        world=world,
        snapshot_times_s=snapshot_times_s,
        platform=platform,
        publish=publish,  # the perceptual GNG on cognition/graph (the display's map, the waypoint planner)
        prior_from_samples=cfg.sensitivity.prior_from_samples,  # where (b)'s prior is read
        prior_effective=cfg.sensitivity.prior_effective,
        prior_agreement=cfg.sensitivity.prior_agreement,
    )


def warm_up_cognition(cfg: SystemConfig) -> None:
    """Run a throwaway cognition node over a small synthetic map and a few hundred leans, so the
    numba kernels are loaded before a wall-clock loop needs them (their first calls take about a
    second, which would starve a live operator's mattress). The real node is not touched."""
    from pacavatar.msgs import OccupancyGrid, Pose2D, SlamMap

    node = make_cognition(replace(cfg, session=replace(cfg.session, cognition_map="slam")))
    cells = np.zeros((60, 60), dtype=np.int8)
    cells[[0, -1], :] = 100
    cells[:, [0, -1]] = 100
    node.on_message(
        keys.SLAM_MAP, SlamMap(t_s=0.0, grid=OccupancyGrid(data=cells, resolution_m=0.05, origin_xy=(-1.5, -1.5)))
    )
    node.on_message(keys.SLAM_POSE, Pose2D(t_s=0.0, x_m=0.0, y_m=0.0, theta_rad=0.0))
    for i in range(300):
        node.step(i * 0.02, None, np.array([0.5 * math.sin(i / 10.0), 0.5 * math.cos(i / 7.0)]))


def build_operator(
    cfg: SystemConfig,
    clock: SimClock,
    publish: Publish,
    specs: OperatorDevices = OperatorDevices(),
    *,
    script: CalibrationScript | None = None,
    world: Any = None,
    scenario: Any = None,
    cognition: Any = None,
    sensitivity: Any = None,
    snapshot_times_s: tuple[float, ...] = (),
    model: Any = None,
) -> OperatorSide:
    """The operator side: mattress and belt from their specs (a simulated mattress brings the
    simulated patient and the person at the display), the cognition node if
    ``cfg.session.run_cognition`` and none is given, sensitivity control, the eye tracker, and the
    operator node. ``world`` is only for ``cognition_map = "world"``. ``model``: the operator's
    loaded model (``load_operator_model``), whose platform the cognition node is built on (then
    ``apply_operator_model`` puts the rest in)."""
    sc = cfg.session
    mat_kind = dev.parse_spec(specs.mat)[0]
    patient = make_patient(cfg) if mat_kind in ("sim", "emulated") else None
    ctx = dev.DeviceContext(clock=clock, config=cfg, patient=patient)
    mat = dev.create(dev.MATS, specs.mat, ctx, "mat")
    belt = dev.create(dev.BELTS, specs.belt, ctx, "belt")
    if cognition is None and sc.run_cognition:
        platform = None if model is None else model.platform
        cognition = make_cognition(cfg, world, snapshot_times_s, platform=platform, publish=publish)
    if sensitivity is None:
        from pacavatar.act.sensitivity import SensitivityControl

        sensitivity = SensitivityControl(cfg.sensitivity)
    if cognition is not None and hasattr(cognition, "follow_feedforward"):
        cognition.follow_feedforward(sensitivity)  # (b)'s prior keeps what was fed forward (prior_effective)
    person = None
    camera_model = None
    if patient is not None:
        if scenario is None:
            from pacavatar.world.scenario import load_scenario

            scenario = load_scenario(sc.scenario or None)
        from pacavatar.perceive.camera_model import CameraModel

        camera_model = CameraModel(scenario.camera.model_config())
        person = PersonAtDisplay(patient, camera_model, cfg.line, publish)
    ctx.person = person
    gaze = dev.create_gaze(specs.gaze, ctx)  # nodes/devices.py: sim, mouse, websocket:URL, tobii[:ADDRESS], none
    node = OperatorNode(
        mat,
        belt,
        publish,
        clock.now,
        drive=cfg.drive,
        belt_cfg=cfg.belt,
        cognition=cognition,
        sensitivity=sensitivity,
        settle_fraction=sc.calib_settle_fraction,
        gaze=gaze,
        camera_model=camera_model,  # the waypoint mode's projection (the default webcam when None)
    )
    if script is None:
        script = CalibrationScript.for_session(sc, steady=cfg.steady)
    return OperatorSide(node=node, devices=ctx, script=script, patient=patient, person=person, cognition=cognition)


def load_operator_model(model_dir: str | Path | None) -> Any:
    """The operator's model folder (``nodes/model_store.py``) read before the parts are built:
    None without a folder or for an absent/empty one; ``ModelError`` for an unusable one."""
    if model_dir is None:
        return None
    from pacavatar.nodes import model_store

    return model_store.load_model(model_dir)


def apply_operator_model(
    model: Any,
    model_dir: str | Path | None,
    publish: Publish,
    *,
    robot: RobotNode | None = None,
    operator_side: OperatorSide | None = None,
    t_s: float = 0.0,
    use_saved_calibration: bool = False,
) -> list[str]:
    """Put a loaded model into the built parts (the cognition node, already on the model's platform,
    gets its state; the robot's SLAM relocalises in the saved map; with ``use_saved_calibration``
    the operator node takes the saved calibration) and announce it on ``events`` (``model.loaded``).
    Both runners call this: the lockstep session and the live operator. Returns what was applied."""
    from pacavatar.nodes import model_store

    applied = model_store.apply_model(
        model,
        cognition=None if operator_side is None else operator_side.cognition,
        robot=robot,
        operator=None if operator_side is None else operator_side.node,
        on_event=lambda ev: publish(keys.EVENTS, ev),
        use_saved_calibration=use_saved_calibration,
    )
    detail = f"session {model.sessions + 1} of this model: " + ("; ".join(applied) or "nothing to apply")
    data = {"path": "" if model_dir is None else str(model_dir)}
    publish(keys.EVENTS, Event(t_s=t_s, kind=EventKind.MODEL_LOADED, detail=detail, source="session", data=data))
    return applied


def save_operator_model(
    model_dir: str | Path,
    previous: Any,
    *,
    robot: RobotNode | None = None,
    operator_side: OperatorSide | None = None,
    slam_map: Any = None,
) -> Any:
    """Collect the parts' state into the operator's model (falling back to ``previous`` for what
    this side did not have) and save it atomically; returns the saved model. ``slam_map``: the
    robot's map where the robot node is elsewhere (the live operator's, heard on the bus)."""
    from pacavatar.nodes import model_store

    model = model_store.collect_model(
        cognition=None if operator_side is None else operator_side.cognition,
        robot=robot,
        operator=None if operator_side is None else operator_side.node,
        previous=previous,
        slam_map=slam_map,
    )
    model_store.save_model(model_dir, model)
    return model


def device_stats(
    *ctxs: dev.DeviceContext, robot: RobotNode | None = None, operator: OperatorNode | None = None
) -> dict[str, Any]:
    """Each device's counters and each in-memory port's byte counts, for the report."""
    out: dict[str, Any] = {}
    named: list[tuple[str, Any]] = []
    if robot is not None:
        named += [("base", robot.base), ("lidar", robot.lidar), ("camera", robot.camera)]
    if operator is not None:
        named += [("mat", operator.mat), ("belt", operator.belt)]
    for name, d in named:
        if d is not None:
            out[f"{name} ({type(d).__name__})"] = d.stats()
    for ctx in ctxs:
        for name, port in ctx.ports.items():
            out[f"{name} port bytes host→device / device→host"] = f"{port.bytes_to_device} / {port.bytes_from_device}"
    return out
