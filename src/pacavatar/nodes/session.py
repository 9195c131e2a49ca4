"""The lockstep session: both sides of the avatar in one process, on a simulated clock.

The assembly (``nodes/assembly.py``) builds the robot side and the operator side from one
configuration; this scheduler puts both on one in-process bus (``bus/local.py``) and steps every
component at its own rate (mattress 100 Hz, control 50 Hz, camera 15 Hz, the lidar at its scan
rate, read at the control rate), on integer microseconds, so a seed gives the same session, bit
for bit, however fast the CPU is. The world is advanced to each task's time before the task runs;
a ``pace`` hook (``run(pace=...)``) is called before each world step, which is how
``nodes/watch.py`` keeps simulated time on the wall clock. Components talk only through the bus:
the robot node, the operator node, the person at the display (the simulated patient), the
recorder and the metrics all subscribe to topics, so the same nodes run live on two machines over
Zenoh (``nodes/live/``).

The session's script is the paper's experiment (section IV): the operator goes through the
calibration (empty mattress, neutral posture, leaning as far as comfortable forward, back, left,
right), the robot is armed, and the operator drives the avatar along the red line.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pacavatar.bus import keys
from pacavatar.bus.local import LocalBus
from pacavatar.clock import SimClock
from pacavatar.config import SystemConfig, to_dict, to_toml
from pacavatar.devices.camera.pipelined import PipelinedCamera
from pacavatar.devices.camera.sim import SimCamera
from pacavatar.jit import warm_in_background
from pacavatar.msgs import ControlRequest, Event, EventKind, Phase
from pacavatar.nodes.assembly import (
    OperatorDevices,
    RobotDevices,
    apply_operator_model,
    build_operator,
    build_robot,
    device_stats,
    load_operator_model,
    make_world,
    save_operator_model,
)
from pacavatar.record.metrics import SessionMetrics
from pacavatar.record.recorder import McapRecorder, NullRecorder
from pacavatar.record.report import GazeAnalysis

__all__ = ["Pace", "Session", "SessionResult"]

log = logging.getLogger(__name__)

PIPELINE_SWITCH_INTERVAL_S = 0.0005  # sys.setswitchinterval while a pipelined camera runs (see run())

Pace = Callable[[float, float], None]
"""``pace(now_s, next_s)``: called before the world is stepped from ``now_s`` to ``next_s``."""


@dataclass
class _Task:
    name: str
    rate_hz: float
    fn: Callable[[], None]
    k: int = 0
    next_us: int = 0

    def advance(self) -> None:
        self.k += 1
        self.next_us = int(round(self.k * 1e6 / self.rate_hz))


@dataclass
class SessionResult:
    config: SystemConfig
    metrics: SessionMetrics
    mcap_path: Path | None
    wall_s: float
    sim_s: float
    devices: dict[str, Any] = field(default_factory=dict)
    cognition: Any = None  # the CognitionNode, for the report's figures
    true_map: tuple[Any, tuple[float, float], float] | None = None  # (grid, origin_xy, resolution_m) of the world

    def gaze_analysis(self) -> GazeAnalysis | None:
        """I-VT fixations of the gaze while driving, their attentional points and dwell (for the
        report); None when there were too few samples."""
        from pacavatar.perceive.gaze import attentional_points, dwell_heatmap, ivt_fixations

        m = self.metrics
        t0 = m.drive_t0 if m.drive_t0 is not None else 0.0
        samples = [g for g in m.gaze if g.t_s >= t0]
        if len(samples) <= 10:
            return None
        fx = ivt_fixations(samples)
        if not fx:
            return GazeAnalysis(fixations=[], attentional_points=[], dwell=np.zeros((12, 16)))
        dwell = dwell_heatmap(fx, rows=12, cols=16)
        return GazeAnalysis(fixations=fx, attentional_points=attentional_points(fx), dwell=dwell)

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


class Session:
    """Build with a config, then ``run()``. ``cognition`` and ``sensitivity`` replace the ones the
    config would build (the experiment passes its own sensitivity control to read its lag).
    ``model_dir``: the operator's model folder (``nodes/model_store.py``), loaded here when present
    (``ModelError`` if it is unusable) and saved at the end of a completed ``run()``."""

    def __init__(
        self,
        config: SystemConfig = SystemConfig(),
        mcap_path: str | Path | None = None,
        cognition: Any = None,
        sensitivity: Any = None,
        model_dir: str | Path | None = None,
    ) -> None:
        self.config = config
        sc = config.session
        warm_in_background()  # cold numba cache: compile the later kernels in a helper process
        self.clock = SimClock()
        self.bus = LocalBus()
        self.world = make_world(config)
        self.scenario = self.world.scenario
        pub = self.bus.publish
        # the operator's model (model_store.py): what earlier sessions learnt, loaded before the parts
        self.model_dir = None if model_dir is None else Path(model_dir)
        self.model = load_operator_model(self.model_dir)
        robot_devices = RobotDevices(base=sc.devices, lidar=sc.devices, camera="sim")
        self.robot_side = build_robot(config, self.clock, pub, robot_devices, world=self.world)
        drive_s = sc.duration_s - sc.calibration_s
        moments = tuple(sc.calibration_s + drive_s * f for f in (0.25, 0.5, 0.75)) + (sc.duration_s - 0.05,)
        self.operator_side = build_operator(
            config,
            self.clock,
            pub,
            OperatorDevices(mat=sc.devices, belt=sc.devices, gaze=sc.gaze),
            world=self.world,
            scenario=self.scenario,
            cognition=cognition,
            sensitivity=sensitivity,
            snapshot_times_s=moments,
            model=self.model,
        )
        self.robot = self.robot_side.node
        if sc.camera_pipeline and isinstance(self.robot.camera, SimCamera) and self.robot.camera.prepares:
            # frames made on the second core (threads = 2), or one slot late on this thread (1)
            person = self.operator_side.person  # its line tracking goes with the frame, on the camera's thread
            on_made = person.prepare if person is not None else None
            self.robot.camera = PipelinedCamera(self.robot.camera, threaded=sc.threads > 1, on_made=on_made)
        self.operator = self.operator_side.node
        self.patient = self.operator_side.patient
        self.cognition = self.operator_side.cognition
        self.metrics = SessionMetrics(self.scenario, self.world.line)
        self.recorder: Any = NullRecorder()
        if mcap_path is not None:
            skip = () if sc.record_camera else (keys.CAMERA_IMAGE,)
            self.recorder = McapRecorder(
                mcap_path, config=to_dict(config), config_toml=to_toml(config), skip_topics=skip
            )
        # Wiring: who hears what. The recorder and metrics hear everything.
        self.bus.subscribe_all(self.recorder.on_message)
        self.bus.subscribe_all(self.metrics.on_message)
        for topic, handler in self.robot_side.inputs() + self.operator_side.inputs():
            self.bus.subscribe(topic, handler)
        if self.model is not None:  # the model into the parts (the cognition node was built on its platform)
            apply_operator_model(self.model, self.model_dir, pub, robot=self.robot, operator_side=self.operator_side)

    @property
    def ports(self) -> dict[str, Any]:
        """The in-memory ports of both sides' emulated devices, by device (``base``, ``mat``...)."""
        return {**self.robot_side.devices.ports, **self.operator_side.devices.ports}

    # -- the script -------------------------------------------------------------------------------
    def _run_script(self) -> None:
        now = self.clock.now()
        for step in self.operator_side.advance_script(now):
            if step.phase == Phase.DRIVE:
                self.metrics.drive_started(now)
                self.bus.publish(keys.CONTROL, ControlRequest.arm(now).to_dict())

    def _pose(self) -> None:
        self.bus.publish(keys.WORLD_POSE, self.world.pose())
        for ev in self.world.events():
            self.bus.publish(keys.EVENTS, ev)

    # -- running ----------------------------------------------------------------------------------
    def run(self, progress: bool = False, pace: Pace | None = None) -> SessionResult:
        sc = self.config.session
        end_us = int(round(sc.duration_s * 1e6))
        tasks = [
            _Task("script", 10.0, self._run_script),
            _Task("mat", sc.mat_rate_hz, self.operator.tick_mat),
            _Task("operator", sc.control_rate_hz, self.operator.tick_control),
            _Task("robot", sc.control_rate_hz, self.robot.tick_control),
            _Task("lidar", sc.control_rate_hz, self.robot.tick_lidar),
            _Task("camera", sc.camera_rate_hz, self.robot.tick_camera),
            _Task("pose", sc.pose_rate_hz, self._pose),
        ]
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=int(sc.duration_s), unit="sim s", desc=f"session {sc.profile} seed {sc.seed}", leave=True)
        wall0 = time.perf_counter()
        self.robot.connect()
        self.operator.connect()
        shown = 0
        # the camera's worker (devices/camera/pipelined.py) takes the GIL back after each of its kernels;
        # at the default 5 ms switch interval it waits that long each time behind this loop (a frame then
        # took 15 ms instead of 6, median, measured): a tenth of it while the session runs
        switch_s = sys.getswitchinterval()
        if isinstance(self.robot.camera, PipelinedCamera) and self.robot.camera.threaded:
            sys.setswitchinterval(min(switch_s, PIPELINE_SWITCH_INTERVAL_S))
        try:
            while True:
                t_us = min(t.next_us for t in tasks)
                if t_us > end_us:
                    break
                dt = (t_us - self.clock.now_us) * 1e-6
                if dt > 0:
                    if pace is not None:
                        pace(self.clock.now(), t_us * 1e-6)
                    self.world.step(dt)
                self.clock.set_us(t_us)
                for task in tasks:
                    if task.next_us == t_us:
                        task.fn()
                        task.advance()
                if bar is not None and t_us // 1_000_000 > shown:
                    bar.update(t_us // 1_000_000 - shown)
                    shown = t_us // 1_000_000
        finally:
            sys.setswitchinterval(switch_s)
            self.operator.disconnect()
            self.robot.disconnect()
            end = Event(t_s=self.clock.now(), kind=EventKind.SESSION_END, detail="", source="session")
            self.bus.publish(keys.EVENTS, end)
            self.recorder.close()
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - wall0
        self.metrics.finish(self.clock.now(), self.world)
        if self.model_dir is not None:  # only after a completed run: an interrupted one keeps the old model
            save_operator_model(self.model_dir, self.model, robot=self.robot, operator_side=self.operator_side)
        return SessionResult(
            config=self.config,
            metrics=self.metrics,
            mcap_path=getattr(self.recorder, "path", None),
            wall_s=wall,
            sim_s=sc.duration_s,
            devices=device_stats(
                self.robot_side.devices, self.operator_side.devices, robot=self.robot, operator=self.operator
            ),
            cognition=self.cognition,
            true_map=self.world.occupancy_grid(0.05) if sc.run_slam else None,
        )
