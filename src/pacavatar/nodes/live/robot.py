"""``pacavatar robot``: the robot side of the assembly on Zenoh, on the wall clock.

* **Safety on the robot, independent of the network.** The loop wakes on every command and at the
  watchdog's deadline (``SafetyConfig.watchdog_timeout_ms`` after the last command), so the
  :class:`~pacavatar.act.safety.SafetyLayer` stops the base 300 ms after the commands stop,
  whatever the link does; it then stays stopped until the operator re-arms. The operator's
  liveliness token (lease ``link.lease_ms``) is a second signal: when it goes, the robot disarms
  at once. A base whose port is lost disarms it too. Arm requests are honoured only while the
  operator is alive on the link.
* **One operator at a time.** The control lease (``act/lease.py``) admits only its holder's
  commands (renumbered into the lease's sequence space) and arm requests; lease and release
  requests end at the lease; a takeover disarms. ``_lease_gate`` is the hook, the rules are there.
* **The saved map** of a returning operator (``slam/prior``) is taken only from the lease holder
  (``ControlLease.admit_prior``): it sets the frame the robot maps in. Anyone else's is refused,
  logged and counted (``prior_refused``, the lease's ``prior_not_holder``) and the robot goes on.
* **Status.** The robot publishes its safety state at 10 Hz (``robot/status``) with a boot id and
  answers the operator's time probes at once.
* **Simulation on the wall clock.** With ``sim`` devices the simulated world runs inside this
  program; its ``SimClock`` follows the monotonic wall clock, and the real drivers talk to the
  emulators in memory.
"""

from __future__ import annotations

import argparse
import logging
import math
import secrets
import threading
from typing import Any

from pacavatar.act.lease import ControlLease, redact
from pacavatar.bus import keys
from pacavatar.bus.zenoh_bus import LINK_STATUS, TIME_PING, TIME_PONG, ZenohBus
from pacavatar.cliargs import ArgumentParser
from pacavatar.devices.camera.threaded import ThreadedCamera
from pacavatar.msgs import ControlRequest, Event, EventKind, SlamPrior, WheelCommand
from pacavatar.nodes.assembly import RobotDevices, build_robot
from pacavatar.nodes.live.link import (
    DeviceKeeper,
    Inbox,
    WallSimClock,
    foxglove_server,
    make_recorder,
    run_program,
    write_summary,
)
from pacavatar.nodes.live.relocalise import LiveRelocaliser
from pacavatar.nodes.live_config import RobotLiveConfig, device_spec
from pacavatar.record.recorder import NullRecorder
from pacavatar.sdnotify import SdNotify

__all__ = ["RobotRunner", "robot_main"]

SIM = ("sim", "emulated")  # kinds simulated on this program's world (nodes/devices.py)

log = logging.getLogger(__name__)


class RobotRunner:
    """The robot's program: ``RobotRunner(cfg).run(stop_event) -> exit code``."""

    def __init__(self, cfg: RobotLiveConfig = RobotLiveConfig()) -> None:
        self.cfg = cfg
        self.clock = WallSimClock()
        self.bus = ZenohBus(cfg.link.bus_config("robot"))
        self.inbox = Inbox()
        self.boot_id = secrets.token_hex(4)
        self.operator_alive = False
        self.world: Any = None
        self.node: Any = None
        self.keeper: DeviceKeeper | None = None
        self.recorder: Any = NullRecorder()
        self._last_cmd_rx_s = -math.inf
        self.counters = {
            "commands_rx": 0,
            "wrong_type": 0,
            "arm_refused": 0,
            "bad_ping": 0,
            "liveliness_stops": 0,
            "port_stops": 0,
            "prior_refused": 0,
        }
        self.started = False  # True once run() has connected the bus and opened the recording
        self.lease = ControlLease()  # act/lease.py: one operator at a time (see _lease_gate)
        self.reloc: LiveRelocaliser | None = None

    # -- building -------------------------------------------------------------------------------
    def build(self) -> None:
        c = self.cfg
        specs = RobotDevices(
            base=device_spec(c.base, "base"),
            lidar=device_spec(c.lidar, "lidar"),
            camera=device_spec(c.camera, "camera"),
        )
        side = build_robot(c.system_config(), self.clock, self._publish, specs, guardian=c.guardian)
        self.world = side.world
        self.node = side.node
        n = self.node
        if specs.camera in SIM and n.camera is not None:
            # issue 13 item 4: the simulated camera renders and encodes on its own thread, so the
            # control loop's tick_camera() only hands on the newest frame (devices/camera/threaded.py)
            n.camera = ThreadedCamera(n.camera, self.clock.now, poll_s=0.25 / c.session.camera_rate_hz)
        # emulated in memory on the world this loop steps: connected in the loop; real ones off it
        inline = [k for k, s in (("base", specs.base), ("lidar", specs.lidar), ("camera", specs.camera)) if s in SIM]
        self.keeper = DeviceKeeper(
            {"base": n.base, "lidar": n.lidar, "camera": n.camera}, self._publish, "robot", c.device_retry_ms, inline
        )
        # the operator's saved map (keys.SLAM_PRIOR) is searched off this loop (nodes/live/relocalise.py)
        self.reloc = LiveRelocaliser(self._publish)
        n.scan_hook = self.reloc.scan

    # -- bus plumbing ---------------------------------------------------------------------------
    def _publish(self, topic: str, msg: Any) -> None:
        """What the robot node publishes: recorded, sent, and watched for lost ports."""
        self.recorder.on_message(topic, msg)
        self.bus.publish(topic, msg)
        if topic == keys.EVENTS and isinstance(msg, Event) and EventKind.is_port_lost(msg.kind, "base"):
            self.counters["port_stops"] += 1
            self.node.safety.disarm(self.clock.now(), f"{msg.kind}: {msg.detail}")
        elif (
            topic == keys.EVENTS
            and isinstance(msg, Event)
            and EventKind.is_port_lost(msg.kind, "lidar")
            and self.keeper is not None
        ):
            self.keeper.lost("lidar")  # its reconnect runs on the keeper's thread, not in this loop's read()

    def _on_ping(self, topic: str, msg: Any) -> None:
        """Answer a time probe at once, on Zenoh's thread (no queueing in the round trip)."""
        if not (
            isinstance(msg, dict) and isinstance(msg.get("t_op_s"), (int, float)) and isinstance(msg.get("n"), int)
        ):
            self.counters["bad_ping"] += 1
            return
        self.bus.publish(
            TIME_PONG, {"n": msg["n"], "t_op_s": msg["t_op_s"], "t_robot_s": self.clock.wall(), "boot_id": self.boot_id}
        )

    def _on_operator_alive(self, alive: bool) -> None:
        self.inbox.put("_alive", alive)

    def status(self) -> dict[str, Any]:
        n = self.node
        st = n.safety.state
        base = n.base
        ok = self.keeper.ok if self.keeper is not None else {}
        return {
            "t_s": self.clock.wall(),
            "boot_id": self.boot_id,
            "armed": st.armed,
            "reason": st.reason,
            "bump_latched": st.bump_latched,
            "cliff": st.cliff,
            "safety_counters": dict(st.counters),
            "operator_alive": self.operator_alive,
            "base_connected": bool(getattr(base, "connected", ok.get("base", False))),
            "base_port_lost": bool(getattr(base, "port_lost", False)),
            "devices": dict(ok),
            "bus": self.bus.stats(),
            "counters": dict(self.counters),
            "lease": self.lease.state(self.clock.wall()),
            "relocalisation": self.reloc.status() if self.reloc is not None else {},
        }

    # -- the control lease (act/lease.py): a hook, the rules are there ----------------------------
    def _lease_events(self) -> None:
        for ev in self.lease.events():
            self._publish(keys.EVENTS, ev)

    def _lease_gate(self, req: ControlRequest, now: float) -> bool:
        """Whether a control request may go on to the robot node: lease/release requests end here
        (a takeover disarms), an arm request passes only from the holder, a disarm always."""
        lease, ok = self.lease, True
        if req.request in (ControlRequest.LEASE, ControlRequest.RELEASE):
            d = lease.on_request(req, now)
            if d.revoked is not None and self.node.safety.state.armed:
                self.node.safety.disarm(now, f"control taken over by {d.holder} from {d.revoked.holder}")
            ok = False
        elif req.request == ControlRequest.ARM and not lease.admit_arm(req, now):
            self.counters["arm_refused"] += 1
            ok = False
        self._lease_events()
        return ok

    def _handle(self, topic: str, msg: Any, now: float) -> bool:
        """One inbound message; True if it was a wheel command."""
        node = self.node
        if topic == "_alive":
            self.operator_alive = bool(msg)
            ev = Event(
                t_s=now, kind=EventKind.LINK_OPERATOR_ALIVE if msg else EventKind.LINK_OPERATOR_LOST, source="robot"
            )
            self._publish(keys.EVENTS, ev)
            if not msg and node.safety.state.armed:
                self.counters["liveliness_stops"] += 1
                node.safety.disarm(now, "operator liveliness lost")
            return False
        req = ControlRequest.parse(msg) if topic == keys.CONTROL else None
        # a control request (and a saved map) is recorded with its lease claim replaced by the tag
        self.recorder.on_message(
            topic,
            redact(req.to_dict() if req is not None else msg) if topic in (keys.CONTROL, keys.SLAM_PRIOR) else msg,
        )
        if topic == keys.SLAM_PRIOR:
            if isinstance(msg, SlamPrior):  # (anything else: the relocaliser counts it refused)
                admitted = self.lease.admit_prior(msg, now)  # only the holder moves the robot's frame
                self._lease_events()
                if not admitted:
                    self.counters["prior_refused"] += 1
                    return False
            if self.reloc is not None:
                self.reloc.offer(msg, now, node)
            return False
        if topic == keys.BASE_CMD:
            if not isinstance(msg, WheelCommand):
                self.counters["wrong_type"] += 1
                return False
            cmd = self.lease.admit_command(msg, now)  # the holder's, renumbered; None for anyone else
            self._lease_events()
            if cmd is None:
                return False
            self.counters["commands_rx"] += 1
            self._last_cmd_rx_s = now
            node.on_message(topic, cmd)
            return True
        if topic == keys.CONTROL:
            if req is None:
                self.counters["wrong_type"] += 1
                return False
            if not self._lease_gate(req, now):
                return False
            if req.request == ControlRequest.ARM:
                if not self.operator_alive:
                    self.counters["arm_refused"] += 1
                    return False
                if not node.safety.state.armed:
                    self._last_cmd_rx_s = now  # the safety layer's watchdog counts from the arming too
            node.on_message(topic, req)
        return False

    # -- the loop -------------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> int:
        stop = stop if stop is not None else threading.Event()
        c = self.cfg
        if self.node is None:
            self.build()
        assert self.keeper is not None
        keeper = self.keeper
        fox = None
        sd = SdNotify.from_env()  # systemd Type=notify and WatchdogSec= (docs/deployment.md)
        try:  # start-up inside the error handling: a failure closes the bus, nothing hangs
            self.bus.connect()
            self.bus.declare_alive("robot")
            self.bus.watch_alive("operator", self._on_operator_alive)
            for topic in (keys.BASE_CMD, keys.CONTROL, keys.SLAM_PRIOR):
                self.bus.subscribe(topic, self.inbox.put)
            self.bus.subscribe(TIME_PING, self._on_ping)
            self.recorder = make_recorder(c.record_path, c)  # last: a failed start records nothing
            fox = foxglove_server(c.foxglove_port, self.recorder)
            self.started = True
            node = self.node
            t_start = self.clock.sync()
            keeper.step(t_start)
            period = 1.0 / c.session.control_rate_hz
            watchdog_s = c.safety.watchdog_timeout_ms / 1000.0
            next_control = next_lidar = next_status = t_start
            last_world_t = t_start
            end = t_start + c.duration_s if c.duration_s > 0 else math.inf
            log.info("robot %s up (boot %s)", self.bus.prefix, self.boot_id)
            sd.ready(f"robot {self.bus.prefix} boot {self.boot_id}")
            while not stop.is_set():
                now = self.clock.wall()
                sd.watchdog(now)  # only a loop that goes round keeps systemd from restarting the program
                if now >= end:
                    break
                wake = min(next_control, next_lidar, next_status, end)
                if node.safety.state.armed:
                    wake = min(wake, self._last_cmd_rx_s + watchdog_s + 0.0005)  # the watchdog's deadline
                items = self.inbox.wait(wake - now)
                now = self.clock.sync()
                if self.world is not None and now > last_world_t:
                    self.world.step(now - last_world_t)
                    last_world_t = now
                got_cmd = False
                for topic, msg in items:
                    got_cmd |= self._handle(topic, msg, now)
                keeper.step(now)
                if self.reloc is not None:
                    self.reloc.poll(node)  # a finished search in the operator's saved map
                due = now >= next_control
                armed = node.safety.state.armed
                if keeper("base"):
                    if due or (armed and now >= self._last_cmd_rx_s + watchdog_s):
                        node.tick_control()  # read the base, safety, drive: the full 50 Hz tick
                    elif got_cmd:
                        # A fresh command goes to the wheels at once, through the same safety layer
                        # (bumps, cliffs and wheel drops still reach it on every full tick).
                        node.tick_command()
                if due:
                    next_control += period * max(1, math.floor((now - next_control) / period) + 1)
                if now >= next_lidar:
                    if keeper("lidar"):
                        node.tick_lidar()
                    if keeper("camera"):
                        node.tick_camera()
                    next_lidar = now + 1.0 / c.lidar_read_rate_hz
                if now >= next_status:
                    self.bus.publish(LINK_STATUS, self.status())
                    self._lease_events()  # an expiry found by the status
                    next_status = now + 1.0 / c.status_rate_hz
        finally:
            sd.stopping()
            self._shutdown(fox)
            sd.close()
        return 0

    def _shutdown(self, fox: Any) -> None:
        if self.reloc is not None:
            self.reloc.close()
        if self.keeper is not None:
            self.keeper.close()  # no connect() may run behind the disconnect
        try:
            self.node.disconnect()  # zero drive, stream paused, Passive
        except Exception as exc:  # noqa: BLE001 (the shutdown goes on: summary, recording, bus)
            log.warning("robot disconnect: %s", exc)
        summary = self.status()
        self.recorder.close()
        self.bus.close()
        if fox is not None:
            fox.stop()
        if self.started:  # a program that did not start writes no summary
            write_summary(self.cfg.summary_path, summary)


def robot_main(argv: list[str] | None = None) -> int:
    """``pacavatar robot ...``: the robot's program."""
    p = ArgumentParser(
        prog="pacavatar robot", description="The robot node: Create 2, G4, camera, safety layer, over Zenoh."
    )
    p.add_argument("--base", metavar="create2:URL|sim", help="mobile base (default sim)")
    p.add_argument("--lidar", metavar="g4:URL|sim|none", help="laser scanner (default sim)")
    p.add_argument("--camera", metavar="opencv:N|sim|none", help="camera (default sim)")
    p.add_argument("--slam", action="store_true", default=None, dest="session.run_slam", help="run SLAM on the robot")
    p.add_argument(
        "--guardian", type=_on_off, metavar="on|off", help="a create2 base through the guardian process (default on)"
    )
    p.add_argument(
        "--assist",
        choices=("off", "slow", "stop"),
        default=None,
        dest="assist.level",
        help="obstacle assistance (default stop)",
    )
    own = ("base", "lidar", "camera", "session.run_slam", "guardian", "assist.level")
    return run_program(p, argv, RobotLiveConfig, RobotRunner, own, "robot")


def _on_off(v: str) -> bool:
    if v not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got {v!r}")
    return v == "on"
