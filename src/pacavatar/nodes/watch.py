"""``pacavatar watch``: a simulated session paced to the wall clock, shown on the display.

    pacavatar watch [--profile NAME] [--seed N] [--duration S] [--port P] [--speed X] [--gaze sim|mouse]

The lockstep session (``nodes/session.py``) runs in a background thread with a ``DisplayHub``
subscribed to its bus, and the display is served on ``http://127.0.0.1:P/`` so a clinician can
watch a simulated patient go through the calibration and drive along the red line, and press ARM
and STOP. ``--speed X`` runs X simulated seconds per wall second (default 1, real time).

Pacing (``PacedSession``): the session's scheduler calls its ``pace`` hook before it steps the
world to the next task's time ``t`` (``Session.run(pace=...)``); the hook waits until the wall
clock reaches ``wall0 + (t - t0) / X``. If the
simulation cannot keep up (a slow machine), it runs as fast as it can; once it is more than
``max_lag_s`` behind, the reference is moved so it does not sprint afterwards to catch up.

The page's requests reach the session on the session's own thread (the bus is single-threaded):
ARM and STOP are queued and published on ``control`` before the next world step, as the live
operator does; NEXT ends the calibration phase (``CalibrationScript.request_next``), the clutch,
mode and waypoint go to the operator node. With ``--gaze mouse`` the pointer over the page stands
in for the eye tracker (``MouseGaze``; normalised to the whole page, as an eye tracker's gaze is to
the display): its points are stamped on the session clock, published by the operator node on
``operator/gaze`` like the simulated patient's gaze would be, and operate the display's dwell
targets (``ui/dwell.py``) with no click.
"""

from __future__ import annotations

import argparse
import logging
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pacavatar.bus import keys
from pacavatar.cliargs import ArgumentParser
from pacavatar.config import SessionConfig, SystemConfig
from pacavatar.msgs import ControlRequest, Event, EventKind, Phase
from pacavatar.nodes.assembly import CalibrationScript
from pacavatar.nodes.hooks import SessionHook  # the clinic's --patient/--db (issue 12)
from pacavatar.ui.hub import DisplayHub, DisplayHubConfig

__all__ = ["PacedSession", "SessionHook", "WatchConfig", "main", "make_hub", "phase_durations"]

log = logging.getLogger(__name__)

EXIT_BAD_INPUT = 2


@dataclass(frozen=True, slots=True)
class WatchConfig:
    speed: float = 1.0  # simulated seconds per wall second
    host: str = "127.0.0.1"
    port: int = 8080
    max_lag_s: float = 0.5  # behind the wall clock by more than this -> stop trying to catch up
    gaze: str = "sim"  # "sim": the simulated patient's gaze; "mouse": the mouse over the view
    info_period_s: float = 1.0  # how often (simulated) the clinician panel's figures are refreshed

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0 < self.speed <= 100):
            raise ValueError(f"speed must be in (0, 100], got {self.speed}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if not self.max_lag_s > 0:
            raise ValueError(f"max_lag_s must be > 0, got {self.max_lag_s}")
        if self.gaze not in ("sim", "mouse"):
            raise ValueError(f"gaze must be 'sim' or 'mouse', got {self.gaze!r}")


def phase_durations(sc: SessionConfig) -> tuple[tuple[str, float], ...]:
    """How long each phase of the session's script lasts, as the display shows them."""
    return CalibrationScript.for_session(sc).durations()


def make_hub(cfg: SystemConfig, watch: WatchConfig) -> DisplayHub:
    """The display hub of a watched session: the script's phase durations; the gaze operates the
    dwell targets only when it is the pointer's (``--gaze mouse``): the simulated patient's gaze
    follows the line in the camera image and is not aimed at the display's controls."""
    return DisplayHub(
        DisplayHubConfig(phase_durations_s=phase_durations(cfg.session), gaze_operates=watch.gaze == "mouse")
    )


class _Stopped(Exception):
    """Raised inside the session loop to end a watched session early."""


class PacedSession:
    """A ``Session`` whose simulated time tracks the wall clock times ``speed``, feeding ``hub``.

    ``start()`` runs it on a background thread, ``stop()`` ends it early (the session's own
    ``finally`` disconnects the devices), ``join()`` waits for the end; ``result`` is the
    ``SessionResult`` of a session that ran to its end (None if stopped or failed; ``error``
    then holds the exception, if any). ``wall`` (seconds) and ``wait(seconds) -> stopped`` are the
    wall clock and the pause; tests give fakes.
    """

    def __init__(
        self,
        session: Any,
        hub: DisplayHub,
        config: WatchConfig | None = None,
        wall: Callable[[], float] = time.monotonic,
        wait: Callable[[float], bool] | None = None,
    ) -> None:
        self.config = config or WatchConfig()
        self.session = session
        self.hub = hub
        self._wall = wall
        self._stop = threading.Event()
        self._wait = wait if wait is not None else self._stop.wait  # (seconds) -> True if stopped
        self._requests: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.handled: list[tuple[float, str, Any]] = []  # (session s, request, argument) carried out
        self._thread: threading.Thread | None = None
        self._wall0: float | None = None
        self._sim0 = 0.0
        self._next_info_s = 0.0
        self._next_hold_s = 0.0  # the next hold progress for the display (_show_hold)
        self.lag_resyncs = 0
        self.result: Any = None
        self.error: BaseException | None = None
        self.mouse: Any = None
        # -- wiring: the hub hears everything; page requests queue for the session thread --------
        session.bus.subscribe_all(hub.on_message)
        session.bus.subscribe(keys.EVENTS, self._on_event)
        on_gaze = None
        if self.config.gaze == "mouse":
            from pacavatar.devices.gaze.mouse import MouseGaze

            self.mouse = MouseGaze(clock=session.clock)
            session.operator.gaze = self.mouse  # the operator node connects and reads it
            on_gaze = self.mouse.push
        hub.connect_requests(
            on_arm=self._queue_arm,
            on_stop=self._queue_stop,
            on_gaze=on_gaze,
            on_next=lambda source: self._requests.put(("next", source)),
            on_clutch=lambda drive: self._requests.put(("clutch", bool(drive))),
            on_mode=lambda mode: self._requests.put(("mode", mode)),
            on_waypoint=lambda u, v: self._requests.put(("waypoint", (float(u), float(v)))),
        )
        self._wire_waypoints(session, hub)
        hub.set_link("local", None, "one process: the simulated robot and operator share a bus")
        sc = session.config.session
        hub.set_session_info(
            profile=sc.profile, seed=sc.seed, speed=self.config.speed, gaze=self.config.gaze, state="starting"
        )

    # -- requests from the page (server thread) -------------------------------------------------
    def _queue_arm(self, source: str) -> None:
        self._requests.put((ControlRequest.ARM, ""))

    def _queue_stop(self, reason: str) -> None:
        self._requests.put((ControlRequest.DISARM, reason))

    # -- the waypoint mode (mapnav): the page's mode and target, run on the session thread ---------
    # The simulated person on the mattress follows the mode the page chose: in waypoint mode they sit
    # still (a lean would cancel the target), in lean mode they steer by leaning again. A target
    # chosen while they still lean is set once their lean has stayed faded for 0.5 s (or after
    # PERSON_SETTLE_S); the robot stands still meanwhile (waypoint mode, no target yet).
    PERSON_SETTLE_S = 3.0

    def _wire_waypoints(self, session: Any, hub: DisplayHub) -> None:
        self._pending_target: tuple[float, float, float] | None = None  # u, v, deadline (session s)
        self._still_since: float | None = None  # since when the person's lean is below the cancelling one
        hub.set_camera_model(session.operator.camera_model)  # the planned path drawn into the camera view

    def _person_follows(self, mode: str) -> None:
        patient = self.session.patient
        if patient is not None and self.session.operator.phase == Phase.DRIVE:
            patient.instruct(Phase.NEUTRAL if mode == "waypoint" else Phase.DRIVE)

    def _set_mode(self, mode: str) -> None:
        self.session.operator.set_mode(mode)
        self._person_follows(mode)
        if mode != "waypoint":
            self._pending_target = None

    def _set_waypoint(self, u: float, v: float) -> None:
        op = self.session.operator
        if self.session.patient is not None and op.waypoint.mode != "waypoint" and op.phase == Phase.DRIVE:
            self._set_mode("waypoint")
            self._pending_target = (u, v, self.session.clock.now() + self.PERSON_SETTLE_S)
        else:
            op.set_waypoint(u, v)

    def _settle_pending_target(self) -> None:
        """Set a target chosen while the person still leaned, once their lean has faded."""
        pending = self._pending_target
        if pending is not None:
            op, now = self.session.operator, self.session.clock.now()
            cog = op.last_cog
            if cog is None or math.hypot(cog.nx, cog.ny) >= op.waypoint.config.cancel_lean:
                self._still_since = None
            elif self._still_since is None:
                self._still_since = now
            if (self._still_since is not None and now - self._still_since >= 0.5) or now >= pending[2]:
                self._pending_target = self._still_since = None
                op.set_waypoint(pending[0], pending[1])

    def _drain_requests(self, t_s: float) -> None:
        """Carry out the queued requests on the session thread: ARM and STOP on ``control``, NEXT
        on the calibration script, the clutch, mode and waypoint on the operator node; then the
        display's own events (dwell and click activations) go on ``events``."""
        self._settle_pending_target()
        while True:
            try:
                request, arg = self._requests.get_nowait()
            except queue.Empty:
                break
            self._carry_out(t_s, request, arg)
        for ev in self.hub.take_events():
            self.session.bus.publish(keys.EVENTS, ev)

    def _carry_out(self, t_s: float, request: str, arg: Any) -> None:
        op = self.session.operator
        if request in (ControlRequest.ARM, ControlRequest.DISARM):
            self.session.bus.publish(keys.CONTROL, ControlRequest(t_s, request, arg).to_dict())
        elif request == "next":
            arg = self.session.operator_side.script.request_next(t_s)  # True if a phase ended
        elif request == "clutch":
            op.set_clutch(arg)
        elif request in ("mode", "waypoint"):
            try:  # the waypoint mode (act/waypoint.py), the simulated person following it
                if request == "mode":
                    self._set_mode(arg)
                else:
                    self._set_waypoint(*arg)
            except ValueError as exc:  # a mode the operator node does not know: logged, the session goes on
                log.warning("display request refused: %s", exc)
                arg = None
        self.handled.append((t_s, request, arg))

    def _on_event(self, topic: str, ev: Any) -> None:
        if isinstance(ev, Event) and ev.kind == EventKind.OPERATOR_CALIBRATED:
            self.hub.set_calibration(self.session.operator.calibration)

    # -- pacing (session thread) ----------------------------------------------------------------
    def pace(self, now_s: float, target_s: float) -> None:
        """The session's pacing hook: wait until the wall clock reaches simulated ``target_s``."""
        self._drain_requests(now_s)
        self._show_hold(now_s)
        wall = self._wall()
        if self._wall0 is None:
            self._wall0, self._sim0 = wall, now_s
        due = self._wall0 + (target_s - self._sim0) / self.config.speed
        delay = due - wall
        if delay > 0:
            if self._wait(delay):
                raise _Stopped
        elif -delay > self.config.max_lag_s:
            # Too slow to keep up: track the wall clock from here instead of sprinting later.
            self._wall0 = wall - (target_s - self._sim0) / self.config.speed
            self.lag_resyncs += 1
        if self._stop.is_set():
            raise _Stopped
        if target_s >= self._next_info_s:
            self._next_info_s = target_s + self.config.info_period_s
            elapsed = wall - self._wall0
            info: dict[str, Any] = {
                "state": "running",
                "real_time_x": round((target_s - self._sim0) / elapsed, 2) if elapsed > 0 else None,
            }
            if self.lag_resyncs:
                info["lag_resyncs"] = self.lag_resyncs  # shown only once the machine fell behind
            self.hub.set_session_info(**info)

    HOLD_PERIOD_S = 0.1

    def _show_hold(self, now_s: float) -> None:
        """The adaptive calibration's steady hold on the display's progress bar (10 Hz; the timed
        script's bar stays the phase's timer)."""
        if now_s < self._next_hold_s:
            return
        self._next_hold_s = now_s + self.HOLD_PERIOD_S
        side = getattr(self.session, "operator_side", None)
        script = getattr(side, "script", None)
        if script is not None and script.adaptive:
            held = script.hold_progress()
            self.hub.set_hold_progress(0.0 if held is None else held)  # (0 between: each phase starts there)

    # -- running --------------------------------------------------------------------------------
    def run(self) -> Any:
        """Run the session here (blocking) until its end or ``stop()``."""
        try:
            self.result = self.session.run(pace=self.pace)
            self.hub.set_session_info(state="ended")
        except _Stopped:
            self.hub.set_session_info(state="stopped")
            log.info("watched session stopped at %.2f s", self.session.clock.now())
        except Exception as exc:  # a failing session must not take the display down with it
            self.error = exc
            self.hub.set_session_info(state=f"failed: {type(exc).__name__}: {exc}")
            log.exception("watched session failed")
        return self.result

    def start(self) -> PacedSession:
        self._thread = threading.Thread(target=self.run, name="watched-session", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the session thread; True once it has finished."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()


def _parser() -> argparse.ArgumentParser:
    d = WatchConfig()
    p = ArgumentParser(
        prog="pacavatar watch",
        description="Watch a simulated session on the operator's display, paced to the wall clock.",
    )
    p.add_argument(
        "--profile", default=None, metavar="NAME", help="patient profile name or TOML file (default healthy)"
    )
    p.add_argument("--seed", type=int, default=None, metavar="N", help="random seed (default 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default 200)")
    p.add_argument(
        "--host",
        default=d.host,
        metavar="ADDR",
        help=f"address to serve on (default {d.host}; another needs --insecure)",
    )
    p.add_argument("--port", type=int, default=d.port, metavar="P", help=f"port (default {d.port}; 0 picks a free one)")
    p.add_argument(
        "--insecure", action="store_true", help="serve on a non-loopback --host (warns every minute while it runs)"
    )
    p.add_argument(
        "--speed", type=float, default=d.speed, metavar="X", help="simulated seconds per wall second (default 1)"
    )
    p.add_argument(
        "--gaze",
        choices=("sim", "mouse"),
        default=d.gaze,
        help="gaze from the simulated patient (default) or the mouse over the view",
    )
    p.add_argument("--config", default=None, metavar="FILE", help="a TOML file overriding any config field")
    p.add_argument(
        "--exit-at-end", action="store_true", help="stop serving when the session ends (default: serve until Ctrl-C)"
    )
    return p


def _bad(msg: str) -> int:
    print(f"pacavatar watch: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def build(args: argparse.Namespace) -> tuple[SystemConfig, WatchConfig]:
    """Config from the command line; raises ValueError (ConfigError, ProfileError...) on bad input."""
    from pacavatar.config import load_config
    from pacavatar.security import check_web_bind
    from pacavatar.world.patient import load_profile
    from pacavatar.world.scenario import load_scenario

    watch = WatchConfig(speed=args.speed, host=args.host, port=args.port, gaze=args.gaze)
    check_web_bind(f"{watch.host}:{watch.port}", "--host", args.insecure)  # the page's ARM stays local
    o: dict[str, Any] = {}
    for name, key in (("duration", "duration_s"), ("seed", "seed"), ("profile", "profile")):
        v = getattr(args, name)
        if v is not None:
            o[key] = v
    if watch.gaze == "mouse":
        o["gaze"] = "none"  # no simulated gaze: the mouse feeds the operator node instead
    cfg = load_config(args.config, {"session": o} if o else {})
    load_profile(cfg.session.profile)
    load_scenario(cfg.session.scenario or None)
    return cfg, watch


def main(argv: list[str] | None = None, hook: SessionHook | None = None) -> int:
    """``pacavatar watch ...``; returns the exit code (2 on bad input)."""
    parser = _parser()
    if hook is not None:
        hook.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        cfg, watch = build(args)
    except (ValueError, OSError) as exc:  # ConfigError, ProfileError, ScenarioError are ValueErrors
        return _bad(str(exc))
    if hook is not None and (err := hook.check(args)) is not None:
        return _bad(err)
    from pacavatar.nodes.session import Session
    from pacavatar.security import InsecureWarner, is_loopback_endpoint
    from pacavatar.ui.server import ServerThread, create_app

    hub = make_hub(cfg, watch)
    paced = PacedSession(Session(cfg), hub, watch)
    server = ServerThread(create_app(hub), watch.host, watch.port)
    try:
        server.start()
    except (RuntimeError, TimeoutError, OSError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        print(f"pacavatar watch: error: cannot serve on {watch.host}:{watch.port} ({why})", file=sys.stderr)
        return 1
    warner = None
    if not is_loopback_endpoint(f"tcp/{watch.host}:{watch.port}"):  # only with --insecure (build checked)
        warner = InsecureWarner(f"INSECURE: the display {server.url} is reachable from the network").start()
    print(
        f"display: {server.url}  (session: {cfg.session.profile}, seed {cfg.session.seed}, "
        f"{cfg.session.duration_s:.0f} s at {watch.speed:g}x; Ctrl-C to quit)",
        flush=True,
    )
    paced.start()
    try:
        paced.join()
        if paced.error is not None:
            print(f"pacavatar watch: the session failed: {paced.error}", file=sys.stderr)
        elif hook is not None and paced.result is not None and (line := hook.finished(args, paced.result)):
            print(line, flush=True)
        if not args.exit_at_end:
            threading.Event().wait()  # keep showing the end of the session until Ctrl-C
    except KeyboardInterrupt:
        pass
    finally:
        paced.stop()
        paced.join(5.0)
        server.stop()
        if warner is not None:
            warner.stop()
    return 1 if paced.error is not None else 0


if __name__ == "__main__":
    raise SystemExit(main())
