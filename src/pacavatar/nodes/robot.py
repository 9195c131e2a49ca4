"""The robot node: the avatar's side of the cycle (base, lidar, camera, odometry, safety).

It takes ``WheelCommand`` messages and control requests from the bus and publishes what the robot
senses. The safety layer is local to this node: whatever the bus does, only ``SafetyLayer.output``
reaches the wheels, and it stops the base when commands go stale.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from pacavatar.act.assist import AssistConfig, ObstacleAssist
from pacavatar.act.safety import SafetyConfig, SafetyLayer
from pacavatar.bus import keys
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.msgs import BaseState, ControlRequest, Event, EventKind, Odometry, Pose2D, SlamMap, WheelCommand
from pacavatar.perceive.odometry import EncoderOdometry, compose_increment

__all__ = ["RobotNode"]

Publish = Callable[[str, Any], None]


class SlamGate:
    """A motion filter in front of SLAM: a scan is matched only once the base has moved
    ``min_travel_m`` or turned ``min_turn_deg`` since the last matched scan, or ``max_interval_s``
    has passed (Cartographer's motion filter, applied to matching as well as insertion). Between
    matches the pose is the last corrected pose composed with the odometry since then.

    The avatar moves ~1-2 cm per scan at line-tracing speeds, so most scans add nothing the next
    one will not; matching them all cost ~30 ms per simulated second.
    """

    def __init__(self, min_travel_m: float = 0.04, min_turn_deg: float = 3.0, max_interval_s: float = 1.0) -> None:
        self.min_travel_m = min_travel_m
        self.min_turn_rad = math.radians(min_turn_deg)
        self.max_interval_s = max_interval_s
        self._pose: Pose2D | None = None
        self._odom: Odometry | None = None
        self.matched_scans = 0
        self.predicted_scans = 0

    def due(self, t_s: float, odom: Odometry) -> bool:
        o = self._odom
        if o is None or self._pose is None:
            return True
        dth = abs(math.atan2(math.sin(odom.theta_rad - o.theta_rad), math.cos(odom.theta_rad - o.theta_rad)))
        return (
            math.hypot(odom.x_m - o.x_m, odom.y_m - o.y_m) >= self.min_travel_m
            or dth >= self.min_turn_rad
            or t_s - self._pose.t_s >= self.max_interval_s
        )

    def matched(self, pose: Pose2D, odom: Odometry) -> None:
        self._pose, self._odom = pose, odom
        self.matched_scans += 1

    def reset(self) -> None:
        """Forget the last matched pose (the SLAM was replaced): the next scan is matched."""
        self._pose = self._odom = None

    def predict(self, t_s: float, odom: Odometry) -> Pose2D:
        """The last corrected pose composed with the odometry increment since it."""
        p, o = self._pose, self._odom
        assert p is not None and o is not None
        self.predicted_scans += 1
        return compose_increment(p, o, odom, t_s)


class RobotNode:
    def __init__(
        self,
        base: MobileBase,
        lidar: Lidar | None,
        camera: Camera | None,
        publish: Publish,
        clock: Callable[[], float],
        safety: SafetyConfig = SafetyConfig(),
        slam: Any = None,
        map_period_s: float = 2.0,
        slam_gate: SlamGate | None = None,
        assist: AssistConfig = AssistConfig(level="off"),  # the assembly passes the config's (default stop)
        assist_period_s: float = 0.1,
    ) -> None:
        self.base = base
        self.lidar = lidar
        self.camera = camera
        self.publish = publish
        self.clock = clock
        self.safety = SafetyLayer(safety)
        self._pending_events: list[Event] = []
        # After the safety layer: it only ever reduces the speed. A robot without a scanner
        # (``--lidar none``) has nothing to assist with: the level is off, and an event says so
        # (a configured scanner whose scans stop is different: its speed is capped).
        if lidar is None and assist.level != "off":
            assist = dataclasses.replace(assist, level="off")
            self._pending_events.append(
                Event(t_s=clock(), kind="assist.unavailable", detail="no scanner: assistance off", source="assist")
            )
        self.assist = ObstacleAssist(assist)
        self.assist_period_s = assist_period_s
        self._last_assist_t = float("-inf")
        self.odometry = EncoderOdometry()
        self.last_state: BaseState | None = None
        self.slam = slam  # perceive.slam.Slam or None: runs on the lidar stream with the odometry
        self.map_period_s = map_period_s
        self._last_map_t = float("-inf")
        self._last_odom: Odometry | None = None
        self.slam_gate = slam_gate if slam_gate is not None else SlamGate()
        self.scan_hook: Any = None  # hook(scan, odom) for every scan SLAM sees (live relocalisation)
        self._last_sent: tuple[int, int] | None = None

    # -- lifecycle --------------------------------------------------------------------------------
    def connect(self) -> None:
        self.base.connect()
        for dev in (self.lidar, self.camera):
            if dev is not None:
                dev.connect()

    def disconnect(self) -> None:
        for dev in (self.camera, self.lidar):
            if dev is not None:
                dev.disconnect()
        self.base.disconnect()

    # -- bus inputs -------------------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any) -> None:
        now = self.clock()
        if topic == keys.BASE_CMD and isinstance(msg, WheelCommand):
            self.safety.command(msg, now)
        elif topic == keys.CONTROL:
            req = ControlRequest.parse(msg)
            if req is None:
                return
            if req.request == ControlRequest.ARM:
                self.safety.arm(now)
            elif req.request == ControlRequest.DISARM:
                self.safety.disarm(now, req.reason or "operator request")
            # lease / release: the live robot program's control lease (act/lease.py) ends them

    # -- ticks ------------------------------------------------------------------------------------
    def tick_control(self) -> None:
        """Read the base, update odometry and safety, send the safe command (50 Hz)."""
        now = self.clock()
        states = self.base.read()
        base_events = self.base.events()
        # A reconnected base may have been reset: its counts start again, so the odometry is
        # re-seeded (not integrated across the jump) from the first state after the reconnection.
        reconnected = EventKind.device_event("base", "reconnected")
        reseed_at = min((ev.t_s for ev in base_events if ev.kind == reconnected), default=None)
        for st in states:
            if reseed_at is not None and st.t_s >= reseed_at:
                self.odometry.reseed()
                reseed_at = None
            prev_mode = self.last_state.mode if self.last_state is not None else None
            self.safety.base_state(st, prev_mode)
            self.last_state = st
            self.publish(keys.BASE_STATE, st)
            self._last_odom = self.odometry.update(st.left_encoder, st.right_encoder, st.t_s)
            self.publish(keys.BASE_ODOM, self._last_odom)
        sent = self.base.drive_pwm(self._output(now))
        self.publish(keys.BASE_CMD_SENT, sent)
        self._flush_events(base_events)
        if now - self._last_assist_t >= self.assist_period_s - 1e-6:
            self._last_assist_t = now
            self.publish(keys.ROBOT_ASSIST, self.assist.status(now))

    def _output(self, now: float) -> WheelCommand:
        """The safety layer's command, through the obstacle assistance."""
        return self.assist.filter(self.safety.output(now), now)

    def tick_command(self) -> None:
        """Send a fresh command to the wheels at once, through the same safety layer, without
        reading the base first (the live runner calls it between control ticks; bumps, cliffs and
        wheel drops still reach the safety layer on every ``tick_control``)."""
        sent = self.base.drive_pwm(self._output(self.clock()))
        self.publish(keys.BASE_CMD_SENT, sent)
        for ev in self.safety.events() + self.assist.events():
            self.publish(keys.EVENTS, ev)

    def tick_lidar(self) -> None:
        if self.lidar is None:
            return
        for scan in self.lidar.read():
            self.publish(keys.LIDAR_SCAN, scan)
            self.assist.scan(scan)
            if self.slam is not None and self._last_odom is not None:
                odom = self._last_odom
                if self.scan_hook is not None:
                    self.scan_hook(scan, odom)
                if self.slam_gate.due(scan.t_s, odom):
                    pose = self.slam.update(scan, odom)
                    self.slam_gate.matched(pose, odom)
                else:
                    pose = self.slam_gate.predict(scan.t_s, odom)
                self.publish(keys.SLAM_POSE, pose)
                if scan.t_s - self._last_map_t >= self.map_period_s:
                    self._last_map_t = scan.t_s
                    self.publish(keys.SLAM_MAP, SlamMap(t_s=scan.t_s, grid=self.slam.occupancy()))

    def tick_camera(self) -> None:
        if self.camera is None:
            return
        frame = self.camera.read()
        if frame is not None:
            self.publish(keys.CAMERA_IMAGE, frame)

    def _flush_events(self, base_events: list[Event]) -> None:
        evs: list[Event] = self._pending_events + self.safety.events() + self.assist.events() + base_events
        self._pending_events = [] + self.base.events()
        for dev in (self.lidar, self.camera):
            if dev is not None:
                evs += dev.events()
        for ev in evs:
            self.publish(keys.EVENTS, ev)
