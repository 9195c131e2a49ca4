"""``pacavatar operator``: the operator side of the assembly on Zenoh, on the wall clock.

* **Command time and sequence across machines.** The operator measures the round trip and the
  robot's clock offset with pings (the sample of least round trip of the last 20 wins) and stamps
  every ``WheelCommand`` and every ``ControlRequest`` in the robot's clock (``_control`` is the one
  place a request is stamped), so the safety layer's 200 ms age limit means 200 ms. Until the
  offset is known, no command leaves.
* **One operator at a time** (``act/lease.py``). The operator asks the robot for the control
  lease (``_lease_step``, twice a second while control is free or its own, once on the display's
  TAKE OVER) and sends commands and arm requests only while the robot's status names its claim as
  the holder; its sequence numbers live in the lease's random window (``LeaseClaim.seq_base``).
  At exit it releases the lease.
* **Cognition on the robot's map.** The cognition node of the operator side learns from the
  robot's SLAM map and pose as they arrive over the bus (when the robot runs ``--slam``). With
  ``--model DIR`` the folder's saved map goes to the robot as the lease holder (``_prior_step``),
  and the robot's live map comes back into the folder at the end (``RobotMap``); a robot not
  localised in the saved map gives the cognition a fresh perceptual GNG (``nodes/live/relocalise.py``).
* **One HTTP server** (the display's FastAPI app, ``ui/server.py``): the page, its ``/api/...``
  endpoints and ``/ws``, plus ``GET /status`` (the link state up / degraded / down, the round trip,
  the robot's safety state, who holds control) and ``POST /arm`` / ``POST /disarm``. All of it is
  behind one ``ui/webguard.py`` guard: Host on every request; the per-run token (written 0600 to
  ``http_token_file`` or the runtime folder, and put in the page) on every POST and the WebSocket;
  a browser's POST also needs the page's Origin and JSON (curl with the token is let through). A
  restarted robot (new boot id) is noticed; re-arming happens only when asked (``/arm``, the
  page's button, or once at start with ``--arm-on-start``).
* **Mattress stale.** No mattress frame for ``mat_stale_ms`` while driving: stop commanding and
  disarm the robot, until frames are back and someone re-arms.
* **Calibration the patient can do alone.** The script is adaptive by default
  (``CalibrationScript``): each posture phase ends once held steady, or on the display's
  "ready/next" (the hub's ``on_next``, or ``POST /next``), at the latest after its timeout. Each
  phase's instruction is on the display, printed on the terminal when there is no ``--display``,
  and spoken where espeak-ng is (``ui/prompts.py``, ``ui/speech.py``). The empty mattress's zero
  is measured once per mattress: ``--mattress-zero FILE`` loads it (no empty phase) or, when the
  file is absent (or with ``--mattress-zero-redo``), measures it and saves it there atomically.
* **Gaze.** ``--gaze sim|mouse|websocket:URL|tobii[:ADDRESS]|none`` through the same registry as
  the lockstep session (``nodes/devices.py``); ``mouse`` is the pointer on the display page. The
  source is connected by the device keeper (off the loop when it may block) and its samples go
  to ``operator/gaze``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import socket
import statistics
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from pacavatar.act.lease import LeaseClaim, redact
from pacavatar.bus import keys
from pacavatar.bus.zenoh_bus import LINK_STATUS, TIME_PING, TIME_PONG, ZenohBus
from pacavatar.cliargs import ArgumentParser
from pacavatar.config import ConfigError
from pacavatar.msgs import ControlRequest, Event, EventKind, Phase, WheelCommand
from pacavatar.nodes.assembly import (
    CalibrationScript,
    OperatorDevices,
    apply_operator_model,
    build_operator,
    load_operator_model,
    make_cognition,
    save_operator_model,
    warm_up_cognition,
)
from pacavatar.nodes.hooks import SessionHook
from pacavatar.nodes.live.link import (
    DeviceKeeper,
    Inbox,
    LinkView,
    WallSimClock,
    foxglove_server,
    jsonable,
    make_recorder,
    percentiles,
    run_program,
    write_summary,
)
from pacavatar.nodes.live.relocalise import FAILED, RELOCALISED, PriorSender, RobotMap
from pacavatar.nodes.live_config import (
    OperatorLiveConfig,
    device_spec,
    parse_host_port,
    read_calibration,
    read_mattress_zero,
    write_mattress_zero,
)
from pacavatar.record.recorder import NullRecorder

__all__ = ["OperatorRunner", "operator_main"]

log = logging.getLogger(__name__)

TAKEOVER = "takeover"  # the display's TAKE OVER, on the inbox: the next lease request takes control
NEXT = "next"  # the display's "ready/next", on the inbox: the current calibration phase ends now
OWN_COGNITION_TOPICS = (keys.OPERATOR_GAZE, keys.OPERATOR_COG, keys.EVENTS)
"""What the cognition hears from this side itself: handed to it as published (``_publish``), not
over the bus (Zenoh delivers a session's own publications back to it, late and decoded again)."""


def operator_name(cfg: OperatorLiveConfig) -> str:
    """The name the robot shows as the control holder: ``operator_name``, else identity@host."""
    return (cfg.operator_name or f"{cfg.link.identity or cfg.link.user or 'operator'}@{socket.gethostname()}")[:64]


class BackgroundCognition:
    """The cognition node stepped on its own thread, beside the operator's loop, not in it.

    The wall-clock scheduler's rule is that nothing in the loop takes longer than a mattress frame:
    a learning step of the cognitive platform takes 50 us typically but up to ~12 ms (on a loaded
    machine several times that), which starved the mattress (``mat_stale_ms``). The loop hands over
    the newest lean and the bus messages and takes the last state back; when the worker is busy,
    the older pending lean is replaced by the newer one (counted in ``skipped``). Only the worker
    thread calls the node.
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._pending: tuple[float, Any, Any] | None = None
        self._messages: list[tuple[str, Any]] = []
        self._state: Any = None
        self._summary: dict[str, float] = {}
        self.steps = 0
        self.skipped = 0
        self.errors = 0
        self._busy = False
        self._thread = threading.Thread(target=self._run, name="operator-cognition", daemon=True)
        self._thread.start()

    # the Cognition protocol of the operator node (nodes/operator.py), on the loop's thread
    def step(self, t_s: float, robot_xy: Any, cog_nxy: Any) -> Any:
        with self._lock:
            if self._pending is not None:
                self.skipped += 1
            self._pending = (t_s, robot_xy, cog_nxy.copy())
            state = self._state
        self._wake.set()
        return state

    def prediction(self, state: Any) -> Any:
        return None if state is None else self.node.prediction(state)

    def follow_feedforward(self, source: Any) -> None:
        """The node keeps what (b) fed forward with each sample (``prior_effective``), as in the
        lockstep session; the worker reads ``source.fed_forward_nx`` (one float) at its step."""
        if hasattr(self.node, "follow_feedforward"):
            self.node.follow_feedforward(source)

    def on_message(self, topic: str, msg: Any) -> None:
        with self._lock:
            self._messages.append((topic, msg))
        self._wake.set()

    def summary(self) -> dict[str, float]:
        with self._lock:
            return {
                **self._summary,
                "steps": float(self.steps),
                "skipped": float(self.skipped),
                "errors": float(self.errors),
            }

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until the worker has taken in everything handed over so far; True if it has."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if not self._messages and self._pending is None and not self._busy:
                    return True
            time.sleep(0.002)
        return False

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(5.0)

    # the worker
    def _run(self) -> None:
        last_summary = -math.inf
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            with self._lock:
                messages, self._messages = self._messages, []
                pending, self._pending = self._pending, None
                self._busy = bool(messages) or pending is not None
            try:
                for topic, msg in messages:
                    self.node.on_message(topic, msg)
                if pending is not None:
                    state = self.node.step(*pending)
                    with self._lock:
                        self._state = state
                        self.steps += 1
                if (
                    (pending is not None or messages)
                    and time.monotonic() - last_summary >= 1.0
                    and hasattr(self.node, "summary")
                ):
                    last_summary = time.monotonic()
                    s = self.node.summary()
                    with self._lock:
                        self._summary = s
            except Exception:  # a failing learning step must not stop the operator's program
                with self._lock:
                    self.errors += 1
                log.exception("cognition step failed")
            finally:
                with self._lock:
                    self._busy = False


class OperatorRunner:
    """The operator's program: ``OperatorRunner(cfg).run(stop_event) -> exit code``."""

    def __init__(self, cfg: OperatorLiveConfig = OperatorLiveConfig()) -> None:
        self.cfg = cfg
        self.clock = WallSimClock()
        self.bus = ZenohBus(cfg.link.bus_config("operator"))
        self.inbox = Inbox()
        self.link = LinkView()
        self.claim = LeaseClaim(operator_name(cfg))  # act/lease.py: this run's claim on control
        self.seq_base = self.claim.seq_base  # the lease's own sequence space (a random 2**40 window)
        self._takeover = False
        self._lease_next_s = 0.0
        self.http_guard: Any = None  # ui.webguard.WebGuard of the HTTP server
        self.http_token_file: Path | None = None
        self.side: Any = None
        self.node: Any = None
        self.keeper: DeviceKeeper | None = None
        self.recorder: Any = NullRecorder()
        self.arm_pending = False
        self._arm_next_s = 0.0
        self._mat_frame = False
        self._deferred: list[tuple[str, Any]] | None = None
        self.hub: Any = None  # ui.hub.DisplayHub while the HTTP server runs
        self._server: Any = None
        self.http_port = 0
        self._last_frame_s = 0.0
        self.mat_stale = False
        self._status: dict[str, Any] = {}
        self.counters = {
            "commands_sent": 0,
            "commands_unsynced": 0,
            "arm_requests": 0,
            "pings": 0,
            "commands_not_holder": 0,
            "lease_requests": 0,
        }
        self._ping_n = 0
        self.started = False  # True once run() has connected the bus, the server and the recording
        self.model: Any = None  # the operator's loaded model (--model DIR), or None
        self._model_events: list[Any] = []  # what loading it said, published once the bus is up
        self.mattress_zero: Any = None  # the saved zero loaded (--mattress-zero FILE), or None: measure it
        self.prompter: Any = None  # ui.prompts.Prompter: each phase's instruction, printed and spoken
        self.gaze: Any = None  # the eye tracker (or the display's pointer), or None
        self.mouse: Any = None  # the MouseGaze the display page feeds (--gaze mouse)
        self.next_requests = {"accepted": 0, "refused": 0}
        self._empty_frames = 0  # loop iterations with mattress frames in the empty phase
        self.prior: PriorSender | None = None  # the model's SLAM map on its way to the robot
        self.robot_map = RobotMap()  # the robot's live SLAM map, heard on the bus: saved into the model
        self._boot_seen: str | None = None  # the robot program's boot id the SLAM frame is of
        self._own_cognition: Any = None  # on_message of the cognition, for OWN_COGNITION_TOPICS

    # -- building -------------------------------------------------------------------------------
    def build(self) -> None:
        from pacavatar.nodes.operator import IdentitySensitivity

        c = self.cfg
        specs = OperatorDevices(
            mat=device_spec(c.mat, "mat"), belt="none" if c.belt == "none" else device_spec(c.belt, "belt"), gaze=c.gaze
        )
        if c.mattress_zero and Path(c.mattress_zero).is_file() and not c.mattress_zero_redo:
            self.mattress_zero = read_mattress_zero(c.mattress_zero)
        sens = None if c.sensitivity else IdentitySensitivity()
        if c.model_dir:
            from pacavatar.nodes.model_store import ModelError

            try:
                self.model = load_operator_model(c.model_dir)
            except ModelError as exc:
                raise ConfigError(f"operator.model_dir: {exc}") from None
        cognition = None
        if c.session.run_cognition:
            warm_up_cognition(c.system_config())  # before the loop: no second-long first calls in it
            platform = None if self.model is None else self.model.platform
            # its cognition/graph (the display's map, the waypoint roadmap) reaches the loop through the inbox
            graph_out = self.inbox.put  # thread-safe: the worker publishes, the loop handles (mapnav)
            cognition = BackgroundCognition(make_cognition(c.system_config(), platform=platform, publish=graph_out))
        self.side = build_operator(
            c.system_config(),
            self.clock,
            self._publish,
            specs,
            sensitivity=sens,
            cognition=cognition,
            script=CalibrationScript(()),
        )
        self.node = self.side.node
        if self.mattress_zero is not None:
            self.node.load_mat_zero(self.mattress_zero)
        self.gaze = self.node.gaze
        if c.gaze == "mouse":
            self.mouse = self.gaze  # fed by the display page (the hub's on_gaze)
        # emulated in memory on the patient this loop steps (and the simulated eyes, the pointer):
        # connected in the loop; real ones (which may wait for an answer) off it
        inline = [
            k for k, s in (("mat", specs.mat), ("belt", specs.belt)) if s.partition(":")[0] in ("sim", "emulated")
        ]
        if c.gaze in ("sim", "mouse"):
            inline.append("gaze")
        if self.model is not None:  # before the worker thread sees any message: the node is still ours
            applied = apply_operator_model(
                self.model,
                c.model_dir,
                lambda topic, ev: self._model_events.append(ev),
                operator_side=self._inner_side(),
                use_saved_calibration=c.model_calibration,
            )
            log.info("model %s: %s", c.model_dir, "; ".join(applied) or "nothing to apply")
            if self.model.slam_map is not None:  # the robot relocalises in it (nodes/live/relocalise.py)
                limit = self.bus.config.payload_limit(keys.SLAM_PRIOR)
                self.prior = PriorSender(self.model.slam_map, limit, claim=self.claim.claim)  # lease-gated
        if cognition is not None:  # (operator/cog only while calibrating: the assembly's CogGate)
            self._own_cognition = self.side.cognition_input
        self.keeper = DeviceKeeper(  # (the eye tracker too: a gaze device never connected reads nothing)
            {"mat": self.node.mat, "belt": self.node.belt, "gaze": self.gaze},
            self._publish,
            "operator",
            c.device_retry_ms,
            inline,
        )
        self.prompter = self._make_prompter()

    def _inner_side(self) -> Any:
        """The operator side with the cognition node itself in place of its thread's wrapper (for
        the model store, which reads and writes the node's platform and state)."""
        cog = self.side.cognition
        return replace(self.side, cognition=cog.node) if isinstance(cog, BackgroundCognition) else self.side

    def _calibrated_from_model(self) -> bool:
        return self.model is not None and self.cfg.model_calibration and self.node.calibration is not None

    def save_model(self) -> bool:
        """Save the operator's model (``--model DIR``): the cognition node's platform and state,
        this session's calibration and the robot's live SLAM map as it last came over the bus
        (``RobotMap``; the loaded model's map when none came, or none in the final frame), on top
        of the loaded model. Call once the cognition thread has stopped. True if a model was saved."""
        if not self.cfg.model_dir or self.side is None:
            return False
        live_map = self.robot_map.saved_map()
        try:
            self.model = save_operator_model(
                self.cfg.model_dir, self.model, operator_side=self._inner_side(), slam_map=live_map
            )
        except OSError as exc:
            log.error("model not saved to %s: %s", self.cfg.model_dir, exc)
            return False
        where = "no robot map heard: the saved one kept" if live_map is None else f"map {live_map.shape[::-1]} cells"
        log.info("model saved to %s (%s)", self.cfg.model_dir, where)
        return True

    def _prior_step(self, now: float) -> None:
        """The model's saved map to the robot (``nodes/live/relocalise.py``): only while this run
        holds the lease (the robot refuses anyone else's map), stamped in the robot's clock. Once
        the robot says how it went: localised, its map continues the saved one (``RobotMap``);
        not, the cognition is told before it hears the robot's map in a frame of its own (its
        places of the saved map's frame go: ``CognitionNode.new_map_frame``)."""
        p = self.prior
        assert p is not None
        off = self.link.offset_s
        status = self.link.robot_status
        if status.get("boot_id") != self.link.boot_id:
            status = {}  # the status of a robot program that has since restarted says nothing of this one
        may = self.link.state(now) == "up" and off is not None and self.claim.holds(status.get("lease"))
        before = p.outcome
        p.step(now, may, status, self._publish, robot_t_s=None if off is None else now + off)
        if before or not p.outcome:
            return
        if p.outcome == RELOCALISED:
            self.robot_map.continues(p.saved.node_xy)
        elif p.outcome == FAILED:
            # (a map too large to send said so on events, which the cognition hears as published)
            reloc = status.get("relocalisation") or {}
            why = reloc.get("reason") or "the robot's relocalisation failed"
            self._new_map_frame(now, f"not localised in the saved map ({why})", p.map_id)

    def _new_map_frame(self, now: float, detail: str, map_id: str = "") -> None:
        """Tell the cognition (through its queue, before anything of the new frame) that the robot
        maps in a frame of its own: it drops the places of the old one (``CognitionNode.new_map_frame``).
        The robot's own event, if any, is recorded as it arrives; this one goes to the cognition only."""
        if self._own_cognition is None:
            return
        ev = Event(
            t_s=now, kind=EventKind.SLAM_RELOCALISATION_FAILED, detail=detail, source="robot", data={"map_id": map_id}
        )
        self._own_cognition(keys.EVENTS, ev)

    def _robot_restart_step(self, now: float) -> None:
        """A restarted robot program (a new boot id) maps from scratch, in a frame of its own
        (its odometry starts again wherever it stands), so the robot map kept for the model starts
        again. With a saved map it is sent again and the robot's new SLAM topics wait for the
        outcome; the places learnt so far stay when they are the saved map's (the robot was
        localised in it, or not told yet: a success puts the new robot in that frame, a failure
        drops them then). Otherwise (not localised in it before, or no saved map) the places are
        of the old robot's own frame and go now."""
        boot = self.link.boot_id
        if boot is None or boot == self._boot_seen:
            return
        first, self._boot_seen = self._boot_seen is None, boot
        if first:
            return
        log.warning("the robot restarted (boot %s): its SLAM maps in a new frame", boot)
        self.robot_map = RobotMap()
        p = self.prior
        if p is not None:
            self.prior = PriorSender(p.saved, p.limit_bytes, p.resend_s, claim=p.claim)
            if p.outcome != FAILED:  # ("too large" says so again, from the new sender)
                return
        self._new_map_frame(now, f"the robot restarted (boot {boot}): its SLAM maps in a new frame")

    # -- calibration ----------------------------------------------------------------------------
    def _load_calibration(self, path: str) -> None:
        mat, op = read_calibration(path)
        self.node.load_calibration(mat, op)

    def _save_calibration(self, path: str) -> None:
        node = self.node
        d = {"mat": jsonable(asdict(node.cog.mat)), "operator": jsonable(asdict(node.calibration))}
        Path(path).write_text(json.dumps(d, indent=1), encoding="utf-8")
        log.info("calibration saved to %s", path)

    def _make_prompter(self) -> Any:
        """Each phase's instruction: on the terminal without a display; aloud where espeak-ng is."""
        import sys

        from pacavatar.ui.prompts import Prompter
        from pacavatar.ui.speech import SpeechUnavailable, make_speaker

        try:
            speaker = make_speaker(self.cfg.speech)
        except SpeechUnavailable as exc:  # checked before start (check_files); gone since
            raise ConfigError(f"operator.speech = 'on': {exc}") from None
        return Prompter(None if self.cfg.display else sys.stdout, speaker)

    def _save_mattress_zero(self) -> None:
        """The empty phase is over: save the zero it measured (``--mattress-zero FILE``)."""
        path = self.cfg.mattress_zero
        if not self._empty_frames:  # a mattress that sent nothing: its zero is not known, keep no file
            log.error("no mattress frame in the empty phase: the mattress zero is not saved to %s", path)
            return
        try:
            write_mattress_zero(path, self.node.cog.mat)
        except OSError as exc:  # the session goes on with the zero it measured
            log.error("mattress zero not saved to %s: %s", path, exc.strerror or exc)
            return
        log.info("mattress zero saved to %s", path)

    def request_next(self, source: str = "display") -> None:
        """End the current calibration phase now (the display's "ready/next"; ``POST /next``)."""
        self.inbox.put("_http", NEXT)

    def _next(self, now: float) -> None:
        if self.side.script.request_next(now):
            self.next_requests["accepted"] += 1
            log.info("calibration phase %s ended on request", self.node.phase)
        else:
            self.next_requests["refused"] += 1
            log.info("'next' ignored: no posture phase to end, or too little of it seen yet")

    def _run_script(self, now: float) -> None:
        for step in self.side.advance_script(now):
            if self.prompter is not None:
                self.prompter.phase(step.phase)
            if step.phase == Phase.NEUTRAL and self.cfg.mattress_zero and self.mattress_zero is None:
                self._save_mattress_zero()  # the empty phase just measured it
            if step.phase == Phase.DRIVE:
                self._last_frame_s = max(self._last_frame_s, now)
                if self.cfg.save_calibration and not self.cfg.calibration_file:
                    self._save_calibration(self.cfg.save_calibration)
                if self.cfg.arm_on_start:
                    self.arm_pending = True

    # -- bus plumbing ---------------------------------------------------------------------------
    def _publish(self, topic: str, msg: Any) -> None:
        """What the operator node publishes: commands re-stamped in the robot's clock."""
        if topic == keys.BASE_CMD and isinstance(msg, WheelCommand):
            off = self.link.offset_s
            if off is None:
                self.counters["commands_unsynced"] += 1
                return
            if not self.holds_control():
                self.counters["commands_not_holder"] += 1  # the robot would refuse it: shown on the display
                return
            wire = WheelCommand(
                t_s=msg.t_s + off, seq=self.seq_base + msg.seq, right_pwm=msg.right_pwm, left_pwm=msg.left_pwm
            )
            self.counters["commands_sent"] += 1
            self._seen(topic, replace(wire, t_s=msg.t_s))  # recorded on this program's clock
            self.bus.publish(topic, wire)
            return
        elif topic == keys.MAT_PRESSURE:
            self._mat_frame = True
        if self._own_cognition is not None and topic in OWN_COGNITION_TOPICS:
            self._own_cognition(topic, msg)  # gaze, centre of gravity and events, as in the lockstep session
        self._seen(topic, redact(msg) if topic == keys.SLAM_PRIOR else msg)  # (the lease claim: its tag only)
        if self._deferred is not None and topic in (keys.MAT_PRESSURE, keys.OPERATOR_COG):
            self._deferred.append((topic, msg))
        else:
            self.bus.publish(topic, msg)

    def _control(self, request: str, now: float, reason: str = "", takeover: bool = False) -> None:
        """The one place a control request is stamped: in the robot's clock when the offset is known.
        Arm, lease and release requests carry this run's lease claim (``act/lease.py``)."""
        t = now + (self.link.offset_s or 0.0)
        claim = self.claim
        if request == ControlRequest.ARM:
            req = claim.arm(t)
        elif request == ControlRequest.LEASE:
            req = claim.request(t, takeover=takeover)
        elif request == ControlRequest.RELEASE:
            req = claim.release(t)
        else:
            req = ControlRequest.disarm(t, reason)
        self.bus.publish(keys.CONTROL, req.to_dict())

    def _seen(self, topic: str, msg: Any) -> None:
        """Everything this program publishes or receives: to the recording and the display."""
        self.recorder.on_message(topic, msg)
        if self.hub is not None:
            self.hub.on_message(topic, msg)

    def _on_pong(self, topic: str, msg: Any) -> None:
        now = self.clock.wall()
        if isinstance(msg, dict) and all(isinstance(msg.get(k), (int, float)) for k in ("t_op_s", "t_robot_s")):
            self.link.pong(msg, now)

    def _on_status(self, topic: str, msg: Any) -> None:
        if isinstance(msg, dict):
            with self.link.lock:
                self.link.robot_status = msg
                self.link.last_status_s = self.clock.wall()

    def _on_robot_alive(self, alive: bool) -> None:
        self.link.robot_alive = alive
        self.inbox.put("_robot_alive", alive)

    def request_arm(self) -> None:
        """Arm the robot as soon as the link is up and the calibration done (the display's button)."""
        self.inbox.put("_http", ControlRequest.ARM)

    def request_disarm(self, reason: str = "operator request") -> None:
        self.inbox.put("_http", (ControlRequest.DISARM, reason))

    def request_takeover(self) -> None:
        """Take control from whoever holds the lease (the display's TAKE OVER)."""
        self.inbox.put("_http", TAKEOVER)

    # -- the HTTP server ------------------------------------------------------------------------
    def _start_server(self, spec: str) -> None:
        """The display's app (``ui/server.py``) with the program's status and arm/disarm routes, all
        behind one WebGuard (``ui/webguard.py``); its token goes to a 0600 file for curl."""
        from fastapi.responses import Response

        from pacavatar.security import token_file, write_private
        from pacavatar.ui.hub import DisplayHub
        from pacavatar.ui.server import ServerThread, create_app
        from pacavatar.ui.webguard import WebGuard

        what = "operator.display" if self.cfg.display else "operator.http"
        host, port = parse_host_port(spec, what)
        self.hub = DisplayHub()
        self.hub.connect_requests(
            on_arm=lambda source: self.request_arm(),
            on_stop=lambda reason: self.request_disarm(reason),
            on_gaze=None if self.mouse is None else self.mouse.push,
            on_next=self.request_next,
        )
        self.hub.connect_takeover(lambda source: self.request_takeover())
        # the display's hands-free requests: the clutch, the drive mode and the gaze target reach the
        # node through the inbox (its thread owns the node)
        if self.node is not None:  # built (run() builds first; a bare server has no node to draw for)
            self.hub.set_camera_model(self.node.camera_model)
        self.hub.connect_requests(
            on_clutch=lambda drive: self.inbox.put("_display", ("clutch", bool(drive))),
            on_mode=lambda mode: self.inbox.put("_display", ("mode", mode)),
            on_waypoint=lambda u, v: self.inbox.put("_display", ("target", (u, v))),
        )
        # Host always; the token on POSTs and /ws; a browser's POST also its Origin and JSON
        self.http_guard = guard = WebGuard(plain_clients=True)
        app = create_app(self.hub, guard=guard)

        @app.get("/status")
        async def status() -> Response:
            # json.dumps as the summary: counters may hold NaN (no sample yet), which JSON proper has not
            body = json.dumps(jsonable(self._status or {"link": "starting"}))
            return Response(content=body, media_type="application/json")

        @app.post("/arm", status_code=202)
        async def arm() -> dict[str, str]:
            self.request_arm()
            return {"accepted": "arm"}

        @app.post("/disarm", status_code=202)
        async def disarm() -> dict[str, str]:
            self.request_disarm()
            return {"accepted": "disarm"}

        @app.post("/next", status_code=202)
        async def next_phase() -> dict[str, str]:
            self.request_next("http")
            return {"accepted": "next"}

        try:
            self._server = ServerThread(app, host, port).start()
        except (OSError, RuntimeError, TimeoutError) as exc:  # the environment (a port in use), not bad input: exit 1
            raise RuntimeError(f"{what} = {spec!r}: cannot serve there ({exc})") from None
        self.http_port = self._server.port
        try:
            self.http_token_file = token_file(self.cfg.http_token_file, self.cfg.link.avatar_id, self.http_port)
            write_private(self.http_token_file, (guard.token + "\n").encode())  # curl -H "X-Pacavatar-Token: $(cat F)"
        except (OSError, ConfigError) as exc:  # ConfigError: security.SecurityError of the runtime folder
            self._server.stop()
            self._server = None
            where = self.cfg.http_token_file or "the runtime folder"
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise ConfigError(f"operator.http_token_file: cannot write the token to {where}: {why}") from None
        log.info(
            "operator display and status on %s (GET /status; POSTs need the token in %s)",
            self._server.url,
            self.http_token_file,
        )

    def _feed_display(self, st: dict[str, Any]) -> None:
        hub = self.hub
        link = {"up": "connected", "degraded": "lost", "down": "lost"}[st["link"]]
        hub.set_link(link, st["rtt_ms"], detail=f"link {st['link']}, robot restarts {st['robot_restarts']}")
        robot = st["robot"]
        if robot.get("armed") is not None:
            hub.set_safety(
                bool(robot["armed"]),
                str(robot.get("reason", "")),
                bool(robot.get("bump_latched")),
                bool(robot.get("cliff")),
            )
        hub.set_control(**st["control"])
        if self.side.script.adaptive:  # the calibration bar shows the steady hold, not the timeout
            held = self.side.script.hold_progress()
            hub.set_hold_progress(0.0 if held is None else held)

    def status(self) -> dict[str, Any]:
        """The program's status: link state, round trip, the robot's safety state."""
        now = self.clock.wall()
        link = self.link
        with link.lock:
            robot = dict(link.robot_status)
            rtts = link.rtts_ms[-50:]
            st: dict[str, Any] = {
                "t_s": now,
                "link": link.state(now),
                "robot_alive": link.robot_alive,
                "rtt_ms": rtts[-1] if rtts else None,
                "rtt_ms_median": statistics.median(rtts) if rtts else None,
                "clock_offset_s": link.offset_s,
                "robot_restarts": link.robot_restarts,
                "robot_boot_id": link.boot_id,
                "robot_status_age_s": now - link.last_status_s if math.isfinite(link.last_status_s) else None,
            }
        names = (
            "armed",
            "reason",
            "bump_latched",
            "cliff",
            "operator_alive",
            "base_connected",
            "base_port_lost",
            "safety_counters",
            "lease",
        )
        st["robot"] = {k: robot.get(k) for k in names}
        st["control"] = self._control_view(robot.get("lease"))
        node = self.node
        st["phase"] = node.phase
        st["calibrated"] = node.calibration is not None
        script = self.side.script
        zero = "loaded" if self.mattress_zero is not None else ("measured" if self.cfg.mattress_zero else "")
        st["calibration"] = {
            "script": "adaptive" if script.adaptive else "timed",
            "ended_by": [list(e) for e in script.ended_by],
            "next_requests": dict(self.next_requests),
            "mattress_zero": zero,
        }
        if self.gaze is not None:
            st["gaze"] = self.gaze.stats()
        st["arm_pending"] = self.arm_pending
        st["mat_stale"] = self.mat_stale
        st["counters"] = dict(self.counters)
        st["bus"] = self.bus.stats()
        st["mat"] = node.mat.stats()
        if self.side.cognition is not None and hasattr(self.side.cognition, "summary"):
            st["cognition"] = self.side.cognition.summary()
        if self.prior is not None:
            p = self.prior
            st["relocalisation"] = {"map_id": p.map_id, "sent": p.sent, "outcome": p.outcome}
        if self.cfg.model_dir:  # the robot's live map for the model (RobotMap)
            st["robot_map"] = {"maps": self.robot_map.maps, "nodes": self.robot_map.nodes}
        return st

    # -- the loop -------------------------------------------------------------------------------
    def run(self, stop: threading.Event | None = None) -> int:
        stop = stop if stop is not None else threading.Event()
        c = self.cfg
        if self.node is None:
            self.build()
        assert self.keeper is not None
        node, keeper = self.node, self.keeper
        fox = None
        try:  # start-up inside the error handling: a failure closes the bus and the server, nothing hangs
            if c.calibration_file:
                self._load_calibration(c.calibration_file)
            self.bus.connect()
            self.bus.declare_alive("operator")
            self.bus.watch_alive("robot", self._on_robot_alive)
            self.bus.subscribe(TIME_PONG, self._on_pong)
            self.bus.subscribe(LINK_STATUS, self._on_status)
            handlers = dict(self.side.inputs())  # what the operator side takes from the bus
            for topic in OWN_COGNITION_TOPICS:  # ... except what it publishes itself (_publish)
                if self._own_cognition is not None and handlers.get(topic) == self._own_cognition:
                    del handlers[topic]
            robot_map = (keys.SLAM_MAP, keys.SLAM_POSE) if c.model_dir else ()  # for the model (RobotMap)
            for topic in dict.fromkeys(
                (*handlers, keys.EVENTS, keys.BASE_STATE, keys.BASE_CMD_SENT, keys.LIDAR_SCAN, *robot_map)
            ):  # (its own events it records as it publishes them: the robot's only, from the bus)
                self.bus.subscribe(topic, self.inbox.put, remote_only=topic == keys.EVENTS)
            if c.display or c.http:
                self._start_server(c.display or c.http)
            self.recorder = make_recorder(c.record_path, c)  # last: a failed start records nothing
            fox = foxglove_server(c.foxglove_port, self.recorder)
            self.started = True
            t0 = self.clock.sync()
            for ev in self._model_events:
                self._publish(keys.EVENTS, replace(ev, t_s=t0))
            if c.calibration_file or self._calibrated_from_model():
                self.side.script = CalibrationScript.drive_only(t0)
            else:
                self.side.script = CalibrationScript.for_session(
                    c.session, t0_s=t0, end_s=math.inf, skip_empty=self.mattress_zero is not None, steady=c.steady
                )
            # the prompts number the postures across the script's rounds ("8/11" for a second hold)
            self.prompter.total = sum(st.phase in Phase.CALIBRATION for st in self.side.script.steps) or None
            end = t0 + c.duration_s if c.duration_s > 0 else math.inf
            control_period = 1.0 / c.session.control_rate_hz
            next_control = next_ping = next_status = t0
            poll_s = c.poll_interval_ms / 1000.0
            log.info("operator %s up", self.bus.prefix)
            while not stop.is_set():
                items = self.inbox.wait(poll_s)
                now = self.clock.sync()
                if now >= end:
                    break
                keeper.step(now)
                node.gaze = self.gaze if keeper("gaze") else None  # read only once connected
                for topic, msg in items:
                    self._handle(topic, msg, now, handlers)
                self._run_script(now)
                self._mat_frame = False
                self._deferred = []
                if keeper("mat"):
                    node.tick_mat()  # frames and centres of gravity wait in _deferred ...
                if self._mat_frame:
                    self._last_frame_s = now
                    self._empty_frames += node.phase == Phase.EMPTY
                    if self.mat_stale:
                        self.mat_stale = False
                        detail = "mattress frames again: re-arm to drive"
                        self._publish(
                            keys.EVENTS,
                            Event(t_s=now, kind=EventKind.OPERATOR_MAT_FRESH, detail=detail, source="operator"),
                        )
                elif (
                    node.phase == Phase.DRIVE
                    and not self.mat_stale
                    and now - self._last_frame_s > c.mat_stale_ms / 1000.0
                ):
                    self._mat_went_stale(now)
                if (self._mat_frame or now >= next_control) and not self.mat_stale:  # a command follows every frame
                    node.tick_control()
                    next_control = now + control_period
                deferred, self._deferred = self._deferred, None
                for topic, msg in deferred:  # ... and leave after the command
                    self.bus.publish(topic, msg)
                if now >= next_ping:
                    self._ping_n += 1
                    self.counters["pings"] += 1
                    self.bus.publish(TIME_PING, {"n": self._ping_n, "t_op_s": self.clock.wall()})
                    next_ping = now + 1.0 / c.ping_rate_hz
                self._arm_step(now)
                self._lease_step(now)
                self._robot_restart_step(now)
                if self.prior is not None:  # the model's saved map to the robot, until it says how it went
                    self._prior_step(now)
                if now >= next_status:
                    self._status = self.status()
                    if self.hub is not None:
                        self._feed_display(self._status)
                    next_status = now + 0.1
        finally:
            self._shutdown(fox)
        return 0

    def _mat_went_stale(self, now: float) -> None:
        """No mattress frame for ``mat_stale_ms``: stop commanding and disarm the robot.

        The operator node would keep turning its last centre of gravity into commands; a pulled
        mattress cable must not leave the robot driving on the last lean. The robot waits for an
        explicit re-arm once frames are back.
        """
        self.mat_stale = True
        self.arm_pending = False
        detail = f"no mattress frame for {self.cfg.mat_stale_ms:.0f} ms"
        log.warning("%s: disarming the robot", detail)
        self._publish(keys.EVENTS, Event(t_s=now, kind=EventKind.OPERATOR_MAT_STALE, detail=detail, source="operator"))
        self._control(ControlRequest.DISARM, now, f"operator: {detail}")

    def _handle(self, topic: str, msg: Any, now: float, handlers: dict[str, Any]) -> None:
        if topic == "_robot_alive":
            kind = EventKind.LINK_ROBOT_ALIVE if msg else EventKind.LINK_ROBOT_LOST
            self._publish(keys.EVENTS, Event(t_s=now, kind=kind, source="operator"))
            return
        if topic == "_http":
            if msg == ControlRequest.ARM:
                self.arm_pending = True
                self._arm_next_s = now
            elif msg == TAKEOVER:
                self._takeover, self._lease_next_s = True, now
            elif msg == NEXT:
                self._next(now)
            else:
                self.arm_pending = False
                self._control(ControlRequest.DISARM, now, msg[1])
            return
        if topic == "_display":  # the display's clutch, drive mode and gaze target
            kind, arg = msg
            try:
                if kind == "clutch":
                    self.node.set_clutch(arg)
                elif kind == "mode":
                    self.node.set_mode(arg)
                else:
                    self.node.set_waypoint(*arg)
            except ValueError as exc:  # a mode the node does not know: logged, the program goes on
                log.warning("display request refused: %s", exc)
            return
        self._seen(topic, msg)
        if self.prior is not None and self.prior.holds(topic):
            return  # the robot's map and pose in a frame about to be replaced by the saved map's
        if topic == keys.SLAM_MAP:
            self.robot_map.on_map(msg)
        elif topic == keys.SLAM_POSE:
            self.robot_map.on_pose(msg)
        handler = handlers.get(topic)
        if handler is not None:
            handler(topic, msg)

    def _arm_step(self, now: float) -> None:
        """Send the arm request (2 Hz) while one is pending, the link up and calibration done."""
        if not self.arm_pending:
            return
        robot = self.link.robot_status
        if robot.get("armed") and now - self.link.last_status_s < 0.5 and robot.get("boot_id") == self.link.boot_id:
            self.arm_pending = False  # done: a later stop waits for the next explicit request
            return
        if now < self._arm_next_s:
            return
        node = self.node
        if (
            self.link.state(now) == "up"
            and node.calibration is not None
            and node.phase == Phase.DRIVE
            and self.link.offset_s is not None
            and self.holds_control()
        ):
            self.counters["arm_requests"] += 1
            self._control(ControlRequest.ARM, now)
        self._arm_next_s = now + 0.5

    # -- the control lease (act/lease.py) -------------------------------------------------------
    def holds_control(self) -> bool:
        """Whether the robot's latest status names this run's claim as the lease holder."""
        return self.claim.holds(self.link.robot_status.get("lease"))

    def _control_view(self, lease: Any) -> dict[str, Any]:
        """Who holds control, for the status and the display."""
        lease = lease if isinstance(lease, dict) else {}
        return {
            "holder": lease.get("holder"),
            "mine": self.claim.holds(lease),
            "me": self.claim.name,
            "expires_in_s": lease.get("expires_in_s"),
            "refused": lease.get("refused"),
        }

    def _lease_step(self, now: float) -> None:
        """Ask for (or renew) control twice a second while it is free or ours, once on a takeover;
        never while another operator holds it (the display says who)."""
        if now < self._lease_next_s or self.link.offset_s is None or self.link.state(now) != "up":
            return
        lease = self.link.robot_status.get("lease")
        free = not isinstance(lease, dict) or lease.get("holder") is None
        if free or self.holds_control() or self._takeover:
            self.counters["lease_requests"] += 1
            self._control(ControlRequest.LEASE, now, takeover=self._takeover and not self.holds_control())
            self._takeover = False
        self._lease_next_s = now + 0.5

    def _shutdown(self, fox: Any) -> None:
        if self.keeper is not None:
            self.keeper.close()  # no connect() may run behind the disconnect
        self.node.gaze = self.gaze  # disconnect() closes it
        try:
            self.node.disconnect()
        except Exception as exc:  # noqa: BLE001 (the shutdown goes on: summary, recording, bus)
            log.warning("operator disconnect: %s", exc)
        if self.holds_control() and self.link.offset_s is not None:
            with contextlib.suppress(Exception):  # a closed link: the lease expires by itself
                self._control(ControlRequest.RELEASE, self.clock.wall())
        if self.prompter is not None:
            self.prompter.close()
        summary = self.status()
        summary["rtt_ms"] = percentiles(self.link.rtts_ms)
        self.recorder.close()
        self.bus.close()
        if self._server is not None:
            self._server.stop()
        if isinstance(self.side.cognition, BackgroundCognition):
            self.side.cognition.close()
        if self.http_token_file is not None:
            with contextlib.suppress(OSError):
                self.http_token_file.unlink()
        if self.started:  # the worker has stopped: the node is ours again
            self.save_model()
        if fox is not None:
            fox.stop()
        if self.started:  # a program that did not start writes no summary
            write_summary(self.cfg.summary_path, summary)


def operator_main(argv: list[str] | None = None, hook: SessionHook | None = None) -> int:
    """``pacavatar operator ...``: the operator's program (``hook``: the clinic's ``--patient``, issue 12)."""
    p = ArgumentParser(
        prog="pacavatar operator", description="The operator node: mattress, belt, equation (1), over Zenoh."
    )
    p.add_argument("--mat", metavar="fsr16:URL|sim", help="pressure mattress (default sim: the simulated patient)")
    p.add_argument("--belt", metavar="vib8:URL|sim|none", help="vibrotactile belt (default none)")
    p.add_argument(
        "--gaze",
        metavar="sim|mouse|websocket:URL|tobii[:ADDRESS]|none",
        help="eye tracker: the simulated patient's eyes (with --mat sim), the pointer on the display page (needs "
        "--display), a Tobii Stream Engine WebSocket bridge, the Tobii Pro SDK; default none",
    )
    p.add_argument("--profile", metavar="NAME", dest="session.profile", help="simulated patient profile (mat sim)")
    p.add_argument(
        "--arm-on-start",
        action="store_true",
        default=None,
        dest="arm_on_start",
        help="arm once the link is up and calibration is done",
    )
    p.add_argument(
        "--calibration", metavar="FILE.json", dest="calibration_file", help="skip the calibration and use this one"
    )
    p.add_argument(
        "--save-calibration", metavar="FILE.json", dest="save_calibration", help="save the calibration when done"
    )
    p.add_argument(
        "--mattress-zero",
        metavar="FILE",
        dest="mattress_zero",
        help="the empty mattress's zero: used if FILE is there (no empty phase), else measured and saved there",
    )
    p.add_argument(
        "--mattress-zero-redo",
        action="store_true",
        default=None,
        dest="mattress_zero_redo",
        help="with --mattress-zero: measure the zero again (keep the mattress empty) and overwrite FILE",
    )
    p.add_argument(
        "--calibration-script",
        choices=("adaptive", "timed"),
        dest="session.calib_script",
        help="adaptive (default): a phase ends once the posture is held steady or on 'next'; timed: fixed times",
    )
    p.add_argument(
        "--speech",
        choices=("on", "off", "auto"),
        help="speak the calibration's instructions with espeak-ng (auto, the default: if it is installed)",
    )
    p.add_argument(
        "--model",
        metavar="DIR",
        dest="model_dir",
        help="the operator's model folder (cognitive platform, calibration, the robot's SLAM map): loaded when "
        "present (its map sent to the robot to relocalise in), saved at the end",
    )
    p.add_argument(
        "--model-calibration",
        action="store_true",
        default=None,
        dest="model_calibration",
        help="with --model: skip the calibration and use the model's saved one",
    )
    p.add_argument(
        "--http",
        metavar="HOST:PORT",
        help="the HTTP server: GET /status, POST /arm|/disarm and the display (default 127.0.0.1:8780; '' = off)",
    )
    p.add_argument(
        "--display", metavar="HOST:PORT", help="serve that HTTP server (with the display page) here instead of --http"
    )
    p.add_argument(
        "--http-token-file",
        metavar="FILE",
        dest="http_token_file",
        help="where the HTTP server's POST token is written, 0600 (default: the runtime folder)",
    )
    p.add_argument(
        "--operator-name",
        metavar="NAME",
        dest="operator_name",
        help="the name the robot shows while this operator holds control (default identity@host)",
    )
    p.add_argument(
        "--no-sensitivity",
        action="store_false",
        default=None,
        dest="sensitivity",
        help="plain equation (1), no sensitivity control",
    )
    p.add_argument(
        "--no-cognition", action="store_false", default=None, dest="session.run_cognition", help="no cognitive platform"
    )
    own = (
        "mat",
        "belt",
        "gaze",
        "session.profile",
        "arm_on_start",
        "calibration_file",
        "save_calibration",
        "model_dir",
        "model_calibration",
        "mattress_zero",
        "mattress_zero_redo",
        "speech",
        "http",
        "display",
        "sensitivity",
        "http_token_file",
        "operator_name",
    )
    extra = ("session.run_cognition", "session.calib_script")
    return run_program(p, argv, OperatorLiveConfig, OperatorRunner, (*own, *extra), "operator", hook)
