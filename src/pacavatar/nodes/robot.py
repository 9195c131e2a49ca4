"""The robot node: the avatar's side of the cycle (base, lidar, camera, odometry, safety).

It takes ``WheelCommand`` messages and control requests from the bus and publishes what the robot
senses. The safety layer is local to this node: whatever the bus does, only ``SafetyLayer.output``
reaches the wheels, and it stops the base when commands go stale.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pacavatar.act.safety import SafetyConfig, SafetyLayer
from pacavatar.bus import keys
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.mobile_base.base import MobileBase
from pacavatar.devices.mobile_base.create2_codec import EncoderOdometry
from pacavatar.msgs import BaseState, Event, SlamMap, WheelCommand

__all__ = ["RobotNode"]

Publish = Callable[[str, Any], None]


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
    ) -> None:
        self.base = base
        self.lidar = lidar
        self.camera = camera
        self.publish = publish
        self.clock = clock
        self.safety = SafetyLayer(safety)
        self.odometry = EncoderOdometry()
        self.last_state: BaseState | None = None
        self.slam = slam  # perceive.slam.Slam or None: runs on the lidar stream with the odometry
        self.map_period_s = map_period_s
        self._last_map_t = float("-inf")
        self._last_odom = None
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
        elif topic == keys.CONTROL and isinstance(msg, dict):
            if msg.get("request") == "arm":
                self.safety.arm(now)
            elif msg.get("request") == "disarm":
                self.safety.disarm(now, str(msg.get("reason", "operator request")))

    # -- ticks ------------------------------------------------------------------------------------
    def tick_control(self) -> None:
        """Read the base, update odometry and safety, send the safe command (50 Hz)."""
        now = self.clock()
        for st in self.base.read():
            prev_mode = self.last_state.mode if self.last_state is not None else None
            self.safety.base_state(st, prev_mode)
            self.last_state = st
            self.publish(keys.BASE_STATE, st)
            self._last_odom = self.odometry.update(st.left_encoder, st.right_encoder, st.t_s)
            self.publish(keys.BASE_ODOM, self._last_odom)
        out = self.safety.output(now)
        sent = self.base.drive_pwm(out)
        self.publish(keys.BASE_CMD_SENT, sent)
        self._flush_events()

    def tick_lidar(self) -> None:
        if self.lidar is None:
            return
        for scan in self.lidar.read():
            self.publish(keys.LIDAR_SCAN, scan)
            if self.slam is not None and self._last_odom is not None:
                self.publish(keys.SLAM_POSE, self.slam.update(scan, self._last_odom))
                if scan.t_s - self._last_map_t >= self.map_period_s:
                    self._last_map_t = scan.t_s
                    self.publish(keys.SLAM_MAP, SlamMap(t_s=scan.t_s, grid=self.slam.occupancy()))

    def tick_camera(self) -> None:
        if self.camera is None:
            return
        frame = self.camera.read()
        if frame is not None:
            self.publish(keys.CAMERA_IMAGE, frame)

    def _flush_events(self) -> None:
        evs: list[Event] = self.safety.events() + self.base.events()
        for dev in (self.lidar, self.camera):
            if dev is not None:
                evs += dev.events()
        for ev in evs:
            self.publish(keys.EVENTS, ev)
