"""Fault tests of the live programs: two processes on loopback, the devices emulated on ptys.

The Create 2 emulator runs in this test process on a pseudo-terminal; the robot program drives it
through the real driver. What the wheels were told is read on the emulator's side (the body's
commanded wheel speeds after every byte chunk the robot wrote), on this process's monotonic clock,
so "stops within 300 ms" is measured where it matters: at the robot's serial port.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from _fakes import WheelSpy
from _live import free_port, wait_for
from pacavatar.bus import keys
from pacavatar.bus.zenoh_bus import LINK_STATUS, TIME_PING, ZenohBus, ZenohBusConfig
from pacavatar.devices.pressure_mat.fsr16_emulator import FSR16Emulator
from pacavatar.devices.transport import PtyEmulator

STOP_WITHIN_S = 0.300


class LeanSource:
    """An operator leaning forward: the front row of the mattress carries more load."""

    def __init__(self) -> None:
        self.lean = True

    def counts(self, t_s: float) -> np.ndarray:
        c = np.full(16, 900, dtype=np.uint16)
        if self.lean:
            c[0:4] += 1800  # row 0 is the operator's front (boards.md)
        return c


class Rig:
    """Robot and operator programs + the emulators; everything torn down in ``close()``."""

    def __init__(self, tmp: Path, via_proxy: bool = False) -> None:
        self.tmp = tmp
        self.port = free_port()
        self.http_port = free_port()
        self.spy = WheelSpy()
        self.base_pty = PtyEmulator(self.spy)
        self.base_link = tmp / "create2"
        os.symlink(self.base_pty.path, self.base_link)
        self.source = LeanSource()
        self.mat_pty = PtyEmulator(FSR16Emulator(self.source))
        self.mat_link = tmp / "fsr16"
        os.symlink(self.mat_pty.path, self.mat_link)
        self.calib = tmp / "calibration.json"
        self.calib.write_text(json.dumps({"mat": {"offsets": [0.0] * 16}, "operator": {"dead_zone": 0.05}}))
        self.procs: dict[str, subprocess.Popen] = {}
        self.proxy: TcpProxy | None = TcpProxy(self.port) if via_proxy else None
        self.status: dict = {}
        self._watch: ZenohBus | None = None

    def start_robot(self, *extra: str) -> None:
        self.procs["robot"] = _spawn(
            self.tmp / "robot.log",
            "robot",
            "--listen",
            f"tcp/127.0.0.1:{self.port}",
            "--base",
            f"create2:{self.base_link}",
            "--lidar",
            "none",
            "--camera",
            "none",
            *extra,
        )

    def start_operator(self, *extra: str) -> None:
        target = self.proxy.port if self.proxy is not None else self.port
        self.procs["operator"] = _spawn(
            self.tmp / "operator.log",
            "operator",
            "--connect",
            f"tcp/127.0.0.1:{target}",
            "--mat",
            f"fsr16:{self.mat_link}",
            "--calibration",
            str(self.calib),
            "--no-sensitivity",
            "--arm-on-start",
            "--http",
            f"127.0.0.1:{self.http_port}",
            "--http-token-file",
            str(self.tmp / "http.token"),
            *extra,
        )

    def watch_robot(self) -> None:
        """A third Zenoh peer that listens to the robot's status."""
        self._watch = ZenohBus(ZenohBusConfig(avatar_id="avatar", connect=(f"tcp/127.0.0.1:{self.port}",)))
        self._watch.connect()
        self._watch.subscribe(LINK_STATUS, lambda t, m: setattr(self, "status", m))

    def operator_status(self) -> dict:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.http_port}/status", timeout=1.0) as r:
            return json.loads(r.read())

    def post(self, path: str) -> None:
        token = (self.tmp / "http.token").read_text().strip()  # the operator's per-run token (ui/webguard.py)
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.http_port}{path}", data=b"", method="POST", headers={"X-Pacavatar-Token": token}
        )
        with urllib.request.urlopen(req, timeout=1.0) as r:
            assert r.status == 202

    def wait_driving(self, timeout_s: float = 20.0) -> None:
        t0 = time.monotonic()
        wait_for(lambda: self.spy.moving_since(t0) and self.spy.is_moving(), timeout_s, "the robot to drive")
        time.sleep(0.3)  # a steady stream of commands
        assert self.spy.is_moving()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in self.tmp.glob("*.log"))

    @contextlib.contextmanager
    def closing_with_logs(self) -> Iterator[Rig]:
        """The rig for a block, closed after it; if the block fails, the programs' logs are printed."""
        try:
            yield self
        except BaseException:
            print(self.logs())
            raise
        finally:
            self.close()

    def close(self) -> None:
        for p in self.procs.values():
            _kill(p)
        if self._watch is not None:
            self._watch.close()
        if self.proxy is not None:
            self.proxy.close()
        self.base_pty.close()
        self.mat_pty.close()


def _spawn(log_path: Path, *args: str) -> subprocess.Popen:
    with open(log_path, "ab") as f:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [sys.executable, "-m", "pacavatar.nodes.live", *args, "-v"], stdout=f, stderr=subprocess.STDOUT
        )


def _kill(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.kill(p.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
        p.kill()
    p.wait(timeout=5)


class TcpProxy:
    """A TCP forwarder on loopback whose ``cut()`` black-holes traffic without closing sockets."""

    def __init__(self, target_port: int) -> None:
        self.target = target_port
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(8)
        self.port = self.srv.getsockname()[1]
        self.cut_event = threading.Event()
        self.closed = threading.Event()
        self.socks: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.closed.is_set():
            try:
                a, _ = self.srv.accept()
            except OSError:
                return
            try:
                b = socket.create_connection(("127.0.0.1", self.target))
            except OSError:  # the robot is not listening yet: the peer will dial again
                a.close()
                continue
            self.socks += [a, b]
            for x, y in ((a, b), (b, a)):
                threading.Thread(target=self._pipe, args=(x, y), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        while not self.closed.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                return
            if self.cut_event.is_set():
                continue  # the cable is cut: bytes vanish, nobody is told
            try:
                dst.sendall(data)
            except OSError:
                return

    def cut(self) -> None:
        self.cut_event.set()

    def close(self) -> None:
        self.closed.set()
        for s in [self.srv, *self.socks]:
            try:
                s.close()
            except OSError:
                pass


@pytest.fixture
def rig(tmp_path: Path):
    with Rig(tmp_path).closing_with_logs() as r:
        yield r


def _assert_stopped_within(spy: WheelSpy, t_fault: float, limit_s: float = STOP_WITHIN_S) -> None:
    wait_for(
        lambda: spy.stopped_after(t_fault) is not None and not spy.is_moving(), 2.0, "a zero-PWM drive after the fault"
    )
    last = spy.last_moving_after(t_fault)
    stop = spy.stopped_after(t_fault)
    assert stop is not None
    # the last Drive PWM that still moved the wheels came at most limit_s after the fault
    if last is not None:
        assert last - t_fault <= limit_s, f"wheels still driven {1000 * (last - t_fault):.0f} ms after the fault"
    assert stop - t_fault <= limit_s + 0.05, f"zero PWM only {1000 * (stop - t_fault):.0f} ms after the fault"
    time.sleep(0.4)
    assert not spy.moving_since(stop + 0.001), "the wheels moved again after the stop"


def _assert_still_until_rearmed(rig: Rig, settle_s: float, what: str) -> None:
    """The wheels stay still for ``settle_s`` from now (``what``: the failure if they move), and
    the operator's re-arm sets them moving again."""
    t0 = time.monotonic()
    time.sleep(settle_s)
    assert not rig.spy.moving_since(t0), what
    rig.post("/arm")
    wait_for(lambda: rig.spy.is_moving(), 3.0, "the robot to drive after the re-arm")


@pytest.mark.slow
def test_operator_killed_robot_stops_within_300_ms(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.wait_driving()
    t_kill = time.monotonic()
    rig.procs["operator"].send_signal(signal.SIGKILL)
    _assert_stopped_within(rig.spy, t_kill)


@pytest.mark.slow
def test_operator_frozen_robot_stops_and_stays_stopped(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.wait_driving()
    op = rig.procs["operator"]
    t_stop = time.monotonic()
    os.kill(op.pid, signal.SIGSTOP)
    try:
        _assert_stopped_within(rig.spy, t_stop)
    finally:
        os.kill(op.pid, signal.SIGCONT)
    t_cont = time.monotonic()
    time.sleep(1.0)  # the thawed operator sends commands again: the robot must wait for a re-arm
    assert not rig.spy.moving_since(t_cont)
    status = rig.operator_status()
    assert status["robot"]["armed"] is False
    assert "watchdog" in status["robot"]["reason"] or "liveliness" in status["robot"]["reason"]


@pytest.mark.slow
def test_network_cut_robot_stops(tmp_path: Path) -> None:
    with Rig(tmp_path, via_proxy=True).closing_with_logs() as rig:
        rig.start_robot()
        rig.start_operator()
        rig.wait_driving()
        t_cut = time.monotonic()
        rig.proxy.cut()
        _assert_stopped_within(rig.spy, t_cut)
        wait_for(lambda: rig.operator_status()["link"] != "up", 3.0, "the operator to show the link down")


@pytest.mark.slow
def test_robot_restart_operator_reconnects_and_robot_waits_for_rearm(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.wait_driving()
    first_boot = rig.operator_status()["robot_boot_id"]
    rig.procs["robot"].send_signal(signal.SIGTERM)
    rig.procs["robot"].wait(timeout=5)
    assert not rig.spy.is_moving()  # a clean exit leaves zero PWM
    wait_for(lambda: rig.operator_status()["link"] != "up", 3.0, "the operator to show the robot gone")
    rig.start_robot()
    wait_for(
        lambda: (s := rig.operator_status())["link"] == "up" and s["robot_boot_id"] not in (None, first_boot),
        10.0,
        "the operator to reconnect to the new robot",
    )
    st = rig.operator_status()
    assert st["robot_restarts"] >= 1
    t_up = time.monotonic()
    time.sleep(1.0)
    assert not rig.spy.moving_since(t_up), "the restarted robot drove without a re-arm"
    assert rig.operator_status()["robot"]["armed"] is False
    rig.post("/arm")
    wait_for(lambda: rig.spy.is_moving(), 3.0, "the robot to drive after the re-arm")


@pytest.mark.slow
def test_base_unplugged_robot_keeps_running_and_reconnects(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.watch_robot()
    rig.wait_driving()
    rig.base_pty.close()  # the USB cable is pulled
    rig.base_link.unlink()
    wait_for(lambda: rig.status.get("base_port_lost") is True, 3.0, "the robot to report the lost port")
    assert rig.status["armed"] is False and "port_lost" in rig.status["reason"]
    assert rig.procs["robot"].poll() is None
    # plug it back in (a new pty behind the same name)
    rig.spy = WheelSpy()
    rig.base_pty = PtyEmulator(rig.spy)
    os.symlink(rig.base_pty.path, rig.base_link)
    wait_for(lambda: rig.status.get("base_port_lost") is False, 8.0, "the robot to reconnect the base")
    _assert_still_until_rearmed(rig, 0.5, "drove after the reconnect without a re-arm")


@pytest.mark.slow
def test_garbage_on_the_bus_is_rejected_and_counted(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.watch_robot()
    rig.wait_driving()
    bus = rig._watch
    assert bus is not None
    wait_for(lambda: "bus" in rig.status, 3.0, "the robot's status")
    rejected0 = rig.status["bus"]["rejected"]
    t0 = time.monotonic()
    rng = np.random.default_rng(0)
    from pacavatar.bus import codec

    for _ in range(300):
        for topic in (keys.BASE_CMD, keys.CONTROL, TIME_PING):
            junk = rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes()
            bus.publish_raw(topic, junk)
        # a well-formed frame of the wrong type on the command key, and a malformed one
        bus.publish(keys.BASE_CMD, {"t_s": 0.0, "request": "arm"})
        bus.publish_raw(
            keys.BASE_CMD, codec._frame(codec.KIND_JSON, codec.schema_name("WheelCommand"), b'{"t_s": "x"}')
        )
        bus.publish(TIME_PING, {"n": "not a number"})
    wait_for(lambda: rig.status["bus"]["rejected"] - rejected0 >= 600, 5.0, "the robot to count the rejected payloads")
    assert rig.procs["robot"].poll() is None
    assert rig.status["counters"]["wrong_type"] >= 1
    assert rig.status["armed"] is True  # still driving: garbage neither crashed nor stopped it
    assert rig.spy.is_moving() and rig.spy.moving_since(t0)


@pytest.mark.slow
def test_mattress_unplugged_operator_keeps_running_robot_stops_and_waits(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.wait_driving()
    t_pull = time.monotonic()
    rig.mat_pty.close()  # the mattress cable is pulled: the operator must not drive on its last lean
    rig.mat_link.unlink()
    _assert_stopped_within(rig.spy, t_pull)
    st = rig.operator_status()
    assert st["mat_stale"] is True and rig.procs["operator"].poll() is None
    assert st["robot"]["armed"] is False and "mattress" in st["robot"]["reason"]
    rig.mat_pty = PtyEmulator(FSR16Emulator(rig.source))  # plugged back in
    os.symlink(rig.mat_pty.path, rig.mat_link)
    wait_for(lambda: rig.operator_status()["mat_stale"] is False, 8.0, "the mattress to reconnect")
    assert rig.operator_status()["mat"]["reconnects"] >= 1
    _assert_still_until_rearmed(rig, 0.5, "drove on the re-plugged mattress without a re-arm")


@pytest.mark.slow
def test_bump_and_wheel_drop_stop_the_robot_and_are_reported(rig: Rig) -> None:
    rig.start_robot()
    rig.start_operator()
    rig.wait_driving()
    t_bump = time.monotonic()
    rig.spy.body.set_faults(bump_left=True)  # the Create 2 reports its left bumper pressed
    # the robot stops within one control tick or two of the sensor frame (15 ms stream, 50 Hz tick)
    _assert_stopped_within(rig.spy, t_bump, limit_s=0.1)
    wait_for(lambda: rig.operator_status()["robot"]["bump_latched"] is True, 2.0, "the operator to show the bump")
    rig.spy.body.set_faults()
    t_drop = time.monotonic()
    rig.spy.body.set_faults(wheel_drop_right=True)
    wait_for(
        lambda: (r := rig.operator_status()["robot"])["armed"] is False and r["reason"] == "wheel drop",
        2.0,
        "a wheel drop to disarm",
    )
    assert not rig.spy.moving_since(t_drop + 0.1)


@pytest.mark.slow
def test_display_page_shows_the_link_and_its_stop_and_arm_buttons_reach_the_robot(rig: Rig) -> None:
    display_port = free_port()
    rig.start_robot()
    rig.start_operator("--display", f"127.0.0.1:{display_port}")
    rig.wait_driving()
    base = f"http://127.0.0.1:{display_port}"

    def page_status() -> dict:
        with urllib.request.urlopen(base + "/api/status", timeout=1.0) as r:
            return json.loads(r.read())

    with urllib.request.urlopen(base + "/", timeout=1.0) as r:  # the page brings this run's token (ui/webguard.py)
        token = re.search(r'name="pacavatar-token" content="([^"]+)"', r.read().decode()).group(1)

    def press(path: str) -> None:
        headers = {"Content-Type": "application/json", "Origin": base, "X-Pacavatar-Token": token}
        req = urllib.request.Request(base + path, data=b"{}", method="POST", headers=headers)
        with urllib.request.urlopen(req, timeout=1.0) as r:
            assert json.loads(r.read())["ok"] is True

    wait_for(
        lambda: page_status()["link"]["state"] == "connected" and page_status()["link"]["rtt_ms"] is not None,
        3.0,
        "the page to show the link",
    )
    t_stop = time.monotonic()
    press("/api/stop")
    _assert_stopped_within(rig.spy, t_stop)
    wait_for(lambda: page_status()["safety"]["armed"] is False, 2.0, "the page to show the robot disarmed")
    press("/api/arm")
    wait_for(lambda: rig.spy.is_moving(), 3.0, "the robot to drive after the page's arm button")
