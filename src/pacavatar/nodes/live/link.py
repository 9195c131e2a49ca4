"""What both live programs share: the wall clock, the inbox from Zenoh's threads, the operator's
view of the link (round trips, the robot's clock offset), device (re)connection off the loop, recording, and
the command line of the link.

The live programs are the wall-clock scheduler of the avatar: each runs one side of the assembly
(``nodes/assembly.py``) on Zenoh, ``robot.py`` the robot side and ``operator.py`` the operator
side; ``demo.py`` runs both as processes on loopback.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import math
import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from pacavatar.bus import keys
from pacavatar.clock import SimClock
from pacavatar.config import ConfigError
from pacavatar.devices.connector import DeviceConnector
from pacavatar.msgs import Event
from pacavatar.nodes.hooks import ProgramResult, SessionHook
from pacavatar.nodes.live_config import check_files, load_live_config, startup_error
from pacavatar.record.recorder import McapRecorder, NullRecorder

__all__ = ["DeviceKeeper", "Inbox", "LinkView", "WallSimClock", "run_program"]

log = logging.getLogger(__name__)

EXIT_BAD_INPUT = 2


class WallSimClock(SimClock):
    """A ``SimClock`` that ``sync()`` moves to the monotonic wall time since it was made.

    The simulated devices and emulators expect a ``SimClock``; live, it follows the wall clock,
    and stays one value between syncs so one loop iteration sees one time.
    """

    __slots__ = ("_t0",)

    def __init__(self) -> None:
        super().__init__()
        self._t0 = time.monotonic()

    def wall(self) -> float:
        return time.monotonic() - self._t0

    def sync(self) -> float:
        t_us = int((time.monotonic() - self._t0) * 1e6)
        if t_us > self.now_us:
            self.set_us(t_us)
        return self.now()


class Inbox:
    """Messages from Zenoh's threads (and the HTTP server's) to the program's loop."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()

    def put(self, topic: str, msg: Any) -> None:
        self._q.put((topic, msg))

    def wait(self, timeout_s: float) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = []
        try:
            out.append(self._q.get(timeout=max(0.0, timeout_s)) if timeout_s > 0 else self._q.get_nowait())
        except queue.Empty:
            return out
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out


class LinkView:
    """The operator's view of the link: round trips, the robot's clock offset, its status."""

    def __init__(self, history: int = 20) -> None:
        self.samples: deque[tuple[float, float]] = deque(maxlen=history)  # (rtt_s, offset_s)
        self.rtts_ms: list[float] = []
        self.offset_s: float | None = None
        self.last_pong_s = -math.inf
        self.robot_alive = False
        self.robot_status: dict[str, Any] = {}
        self.last_status_s = -math.inf
        self.boot_id: str | None = None
        self.robot_restarts = 0
        self.lock = threading.Lock()

    def pong(self, msg: dict[str, Any], now: float) -> None:
        rtt = now - float(msg["t_op_s"])
        if rtt < 0:
            return
        offset = float(msg["t_robot_s"]) - (float(msg["t_op_s"]) + now) / 2.0  # robot = operator + offset
        with self.lock:
            boot = msg.get("boot_id")
            if boot != self.boot_id:
                if self.boot_id is not None:
                    self.robot_restarts += 1
                self.boot_id = boot
                self.samples.clear()
            self.samples.append((rtt, offset))
            self.offset_s = min(self.samples)[1]  # the least-delayed probe has the least error
            self.last_pong_s = now
            self.rtts_ms.append(rtt * 1000.0)

    def state(self, now: float, timeout_s: float = 1.0) -> str:
        fresh = now - self.last_pong_s < timeout_s
        if fresh and self.robot_alive:
            return "up"
        if fresh or self.robot_alive:
            return "degraded"
        return "down"


class DeviceKeeper:
    """Connects a side's devices, and tries again every ``retry_ms`` those that failed or whose
    port was lost (:meth:`lost`): a missing device must not stop the program. Publishes
    ``<name>.connected`` and, once per outage, ``<name>.connect_failed``.

    A real device's ``connect()`` may wait for an answer (a G4 that does not answer costs
    ~0.5-1.5 s per try), so it runs on a :class:`~pacavatar.devices.connector.DeviceConnector`
    thread and :meth:`step` only drains the results: the loop never blocks on a device (issue 10).
    The ``inline`` devices (emulated in memory on the world the loop steps) connect in
    :meth:`step` itself. The loop uses a device only while ``keeper(name)`` is true, so it never
    touches one the connector may be connecting. :meth:`close` before disconnecting the devices.
    """

    def __init__(
        self,
        devices: dict[str, Any],
        publish: Callable[[str, Any], None],
        source: str,
        retry_ms: float,
        inline: Iterable[str] = (),
    ) -> None:
        self.devices = {k: v for k, v in devices.items() if v is not None}
        self.ok: dict[str, bool] = {}
        self.publish = publish
        self.source = source
        self.retry_s = retry_ms / 1000.0
        self.inline = frozenset(inline) & set(self.devices)
        self._next_s = -math.inf
        background = {k: v for k, v in self.devices.items() if k not in self.inline}
        self._connector = DeviceConnector(background, self.retry_s) if background else None
        self._started = False

    def all_ok(self) -> bool:
        return len(self.ok) == len(self.devices) and all(self.ok.values())

    def __call__(self, name: str) -> bool:
        return bool(self.ok.get(name))

    def lost(self, name: str) -> None:
        """``name``'s port was lost: stop using it and connect it again (off the loop if not inline)."""
        if name not in self.devices:
            return
        self.ok[name] = False
        if name in self.inline:
            self._next_s = -math.inf
        elif self._connector is not None:
            self._connector.retry(name)

    def step(self, now: float) -> None:
        if self._connector is not None:
            if not self._started:
                self._started = True
                self._connector.start()
            for name, ok, detail in self._connector.results():
                self._report(now, name, ok, detail)
        if now < self._next_s or all(self.ok.get(k) for k in self.inline):
            return
        for name in sorted(self.inline):
            if self.ok.get(name):
                continue
            try:
                self.devices[name].connect()
            except Exception as exc:  # noqa: BLE001 (a missing device must not stop the program)
                self._report(now, name, False, str(exc))
                continue
            self._report(now, name, True, "")
        self._next_s = now + self.retry_s

    def close(self) -> None:
        """Stop connecting (waits for an attempt in progress, so none runs behind a disconnect)."""
        if self._connector is not None:
            self._connector.close()

    def _report(self, now: float, name: str, ok: bool, detail: str) -> None:
        if ok:
            self.ok[name] = True
            log.info("%s connected", name)
            self.publish(keys.EVENTS, Event(t_s=now, kind=f"{name}.connected", source=self.source))
            return
        if self.ok.get(name) is not False:
            log.warning("%s: %s (retrying every %.0f ms)", name, detail, self.retry_s * 1000)
            self.publish(keys.EVENTS, Event(t_s=now, kind=f"{name}.connect_failed", detail=detail, source=self.source))
        self.ok[name] = False


def jsonable(d: Any) -> Any:
    return json.loads(json.dumps(d, default=str))


def make_recorder(path: str, config: Any) -> Any:
    if not path:
        return NullRecorder()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return McapRecorder(path, config={"live": jsonable(asdict(config))})


def foxglove_server(port: int, recorder: Any) -> Any:
    """A Foxglove live WebSocket server showing what the recorder logs (its context), or None."""
    if port <= 0:
        return None
    if not isinstance(recorder, McapRecorder):
        log.warning("--foxglove shows what is recorded: give --record FILE.mcap too")
        return None
    import foxglove

    # the recorder's channels are what the live server shows
    return foxglove.start_server(host="127.0.0.1", port=port, context=recorder._ctx)  # noqa: SLF001


def write_summary(path: str, summary: dict[str, Any]) -> None:
    if path:
        Path(path).write_text(json.dumps(jsonable(summary), indent=1), encoding="utf-8")


def percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    v = sorted(values)

    def q(p: float) -> float:
        return v[min(len(v) - 1, int(round(p * (len(v) - 1))))]

    return {"n": len(v), "p50": q(0.5), "p99": q(0.99), "max": v[-1]}


# -- the command line both programs share ----------------------------------------------------------
def _install_signals(stop: threading.Event) -> None:
    def handler(signum: int, frame: Any) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)
        if hasattr(signal, "SIGUSR1"):  # every thread's stack to stderr (the log), for a program that will not stop
            try:
                faulthandler.register(signal.SIGUSR1, file=sys.__stderr__ or sys.stderr, all_threads=True)
            except (AttributeError, OSError, ValueError):  # no stderr with a file descriptor (embedded, captured)
                pass


def _link_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("network (Zenoh, peer mode)")
    g.add_argument("--listen", metavar="tcp/HOST:PORT", help="Zenoh endpoint(s) to listen on (comma-separated)")
    g.add_argument("--connect", metavar="tcp/HOST:PORT", help="Zenoh endpoint(s) to connect to (comma-separated)")
    g.add_argument("--avatar-id", metavar="ID", help="the key prefix pacavatar/<ID>/ (several avatars per network)")
    g.add_argument(
        "--multicast-scouting", action="store_true", default=None, help="find peers by UDP multicast (off by default)"
    )
    g.add_argument(
        "--tls",
        metavar="DIR",
        dest="tls_dir",
        help="mutual TLS with the certificates of `pacavatar certs` (use tls/ endpoints)",
    )
    g.add_argument("--user", metavar="NAME", help="Zenoh user/password authentication: this program's user")
    g.add_argument("--password-file", metavar="FILE", help="file holding this program's password")
    g.add_argument(
        "--credentials", metavar="FILE", dest="credentials_file", help="user:password lines accepted from peers"
    )
    g.add_argument(
        "--identity",
        metavar="NAME",
        help="this program's identity: NAME.pem/.key in the --tls folder (default: the role)",
    )
    g.add_argument(
        "--peers", metavar="NAME,...", help="identities allowed to publish to this program (default: the other role)"
    )
    g.add_argument(
        "--insecure",
        action="store_true",
        default=None,
        help="allow a non-loopback link or web page without authentication (warns every minute)",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file with [link] and [robot]/[operator] tables")
    p.add_argument(
        "--record", metavar="FILE.mcap", dest="record_path", help="record what this program publishes and receives"
    )
    p.add_argument("--summary", metavar="FILE.json", dest="summary_path", help="write a JSON summary at exit")
    p.add_argument(
        "--foxglove", metavar="PORT", type=int, dest="foxglove_port", help="Foxglove live WebSocket server on PORT"
    )
    p.add_argument(
        "--duration",
        metavar="S",
        type=float,
        dest="duration_s",
        help="stop after S seconds (default: run until stopped)",
    )
    p.add_argument("--seed", type=int, dest="session.seed", help="seed of the simulated world / patient")
    p.add_argument("--scenario", metavar="FILE", dest="session.scenario", help="scenario TOML of the simulated course")
    p.add_argument("-v", "--verbose", action="count", default=0)


_LINK_FIELDS = (
    "listen",
    "connect",
    "avatar_id",
    "multicast_scouting",
    "tls_dir",
    "user",
    "password_file",
    "credentials_file",
    "identity",
    "peers",
    "insecure",
)
_COMMON = ("record_path", "summary_path", "foxglove_port", "duration_s", "session.seed", "session.scenario")


def bad_input(msg: str) -> int:
    sys.stderr.write(f"pacavatar: error: {msg}\n")
    return EXIT_BAD_INPUT


def run_program(
    p: argparse.ArgumentParser,
    argv: list[str] | None,
    cfg_cls: type,
    runner_cls: type,
    own: tuple[str, ...],
    section: str,
    hook: SessionHook | None = None,
) -> int:
    """What both programs do after declaring their options: config, build, run until a signal.

    ``own`` names the options' destinations, which are the config's fields (``session.seed`` for
    a field of an embedded section). Before anything is built, ``security.program_checks`` refuses
    an open link or web page (one line, exit 2) and, with ``--insecure``, starts the warning that
    repeats every minute while the program runs. A ``hook`` (the clinic's ``--patient``) adds its
    options, checks them before anything is built and takes the recording of a run that ended."""
    from pacavatar.security import program_checks

    _link_args(p)
    if hook is not None:
        hook.add_arguments(p)
    args = p.parse_args(argv)
    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    overrides: dict[str, Any] = {f"link.{k}": getattr(args, k) for k in _LINK_FIELDS}
    for k in own + _COMMON:
        overrides[k] = getattr(args, k, None)
    warner = None
    try:
        cfg = load_live_config(cfg_cls, args.config, overrides, section)
        check_files(cfg)
        if hook is not None and (err := hook.check(args)) is not None:
            raise ConfigError(err)
        warner = program_checks(cfg, section)  # no open link or page without --insecure
        runner = runner_cls(cfg)
        runner.build()
    except ConfigError as exc:
        if warner is not None:
            warner.stop()
        return bad_input(str(exc))
    stop = threading.Event()
    _install_signals(stop)
    try:
        t0 = time.monotonic()
        rc = int(runner.run(stop))
        if hook is not None and rc == 0 and runner.started:
            done = ProgramResult(mcap_path=cfg.record_path, config=cfg, wall_s=time.monotonic() - t0)
            if (line := hook.finished(args, done)) is not None:
                print(line, flush=True)
        return rc
    except ConfigError as exc:  # bad input found while starting (the HTTP server, the calibration)
        return bad_input(str(exc))
    except Exception as exc:  # a start-up failure (port in use...): one line; run() has closed everything
        line = startup_error(exc, runner.started)
        if line is None:
            raise
        sys.stderr.write(f"pacavatar {section}: error: {line}\n")
        return 1
    finally:
        if warner is not None:
            warner.stop()
