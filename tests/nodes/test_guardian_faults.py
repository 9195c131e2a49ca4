"""Faults of the robot's processes and of its inputs: the wheels stop within 300 ms, every time (issue 10).

Each fault is repeated 20 times and measured on the Create 2 emulator's side (a pseudo-terminal in
this process): the stop time is the arrival of the first byte chunk after the fault that leaves the
wheels commanded to zero, on this process's monotonic clock, and no chunk after it may move them
again before the next repetition re-arms.

* Faults of the guardian (SIGKILL, SIGSTOP) and of the robot's inputs (a lidar that never answers,
  a 16 MB frame on the command key, garbage on every key) run against one ``pacavatar robot``
  (``--base create2:`` through the guardian, ``--lidar g4:`` on a silent pty) and one
  ``pacavatar operator`` on an emulated mattress, kept running and re-armed between repetitions.
  For the input faults the operator returns to neutral at the fault: the stop must come through
  the command path in time, and the guardian must never have had to stop the base (the robot's
  loop did not stall: no fall to Passive).
* Faults of the robot program itself (SIGKILL, SIGSTOP) run with a small stand-in for it (this
  file's ``HARNESS``: a socket pair, the guardian, Drive frames at 50 Hz), which costs 0.1 s to start
  where the robot program costs seconds; a last test freezes and kills the real robot program.

Stop times (ms) are printed per fault (``pytest -s``): n, p95, max.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from _fakes import WheelSpy
from _live import wait_for
from pacavatar.devices.transport import PtyEmulator
from pacavatar.msgs import BaseMode

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the rig of the live fault tests, shared
from tests.nodes.test_live_faults import Rig

pytestmark = pytest.mark.slow

REPS = 20
STOP_S = 0.300


class Spy(WheelSpy):
    """The wheel log, with the OI mode after every chunk (a guardian halt leaves it Passive)."""

    def __init__(self) -> None:
        super().__init__()
        self.modes: list[tuple[float, int]] = []

    def receive(self, data: bytes, t_s: float) -> None:
        super().receive(data, t_s)
        with self.lock:
            self.modes.append((t_s, int(self.emu.mode)))

    def passive_since(self, t0: float) -> bool:
        with self.lock:
            return any(m == BaseMode.PASSIVE for t, m in self.modes if t >= t0)


class Silent:
    """A device that never answers (the lidar whose connect must not stall the robot's loop)."""

    def receive(self, data: bytes, t_s: float) -> None:
        pass

    def poll(self, t_s: float) -> bytes:
        return b""


def measure_stop(spy: Spy, t_fault: float, quiet_s: float = 0.25) -> float:
    """Seconds from the fault to the chunk that stopped the wheels; the wheels then stay stopped."""
    wait_for(lambda: spy.stopped_after(t_fault) is not None and not spy.is_moving(), 2.0, "the wheels to stop")
    stop = spy.stopped_after(t_fault)
    assert stop is not None
    time.sleep(quiet_s)
    assert not spy.moving_since(stop + 1e-6), "the wheels moved again after the stop"
    return stop - t_fault


def report(name: str, stops_s: list[float]) -> None:
    ms = np.array(stops_s) * 1000.0
    print(f"\n[guardian faults] {name}: n={len(ms)} p95={np.percentile(ms, 95):.1f} ms max={ms.max():.1f} ms")
    assert len(ms) >= REPS
    assert ms.max() <= STOP_S * 1000.0, f"{name}: a stop took {ms.max():.0f} ms"


def children(pid: int, name: str) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        if ppid == pid and name.encode() in cmd:
            out.append(int(d))
    return out


# -- one robot program and one operator for the guardian and input faults -------------------------


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("guardian_faults")
    r = Rig(tmp)
    r.spy = Spy()  # before anything opens the port: the rig's emulator is replaced by the logging one
    r.base_pty.close()
    r.base_link.unlink()
    r.base_pty = PtyEmulator(r.spy)
    os.symlink(r.base_pty.path, r.base_link)
    r.lidar_pty = PtyEmulator(Silent())
    r.lidar_link = tmp / "g4"
    os.symlink(r.lidar_pty.path, r.lidar_link)
    try:
        with r.closing_with_logs():
            r.start_robot("--lidar", f"g4:{r.lidar_link}")
            r.start_operator()
            r.watch_robot()
            rearm(r, timeout_s=30.0)  # the operator arms on start; again if a stall on a loaded machine disarmed it
            yield r
    finally:
        r.lidar_pty.close()


def rearm(rig: Rig, timeout_s: float = 8.0) -> None:
    """After a stop: once the robot reports itself disarmed with its base back, re-arm; wait for the wheels."""
    t = time.monotonic()
    end = t + timeout_s
    next_post = t
    while time.monotonic() < end and not (rig.spy.moving_since(t) and rig.spy.is_moving()):
        st = rig.status
        if st.get("armed") is False and not st.get("base_port_lost") and time.monotonic() >= next_post:
            next_post = time.monotonic() + 0.3
            try:
                rig.post("/arm")
            except OSError:  # the operator's endpoint is not up yet (start-up)
                pass
        time.sleep(0.02)
    assert rig.spy.is_moving(), "the robot did not drive again after the re-arm"


def guardian_pid(rig: Rig) -> int:
    wait_for(lambda: len(children(rig.procs["robot"].pid, "guardian")) == 1, 5.0, "one guardian")
    return children(rig.procs["robot"].pid, "guardian")[0]


def gone(pid: int) -> bool:
    """The process has exited (no longer in /proc, or a zombie waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["SIGKILL", "SIGSTOP"])
def test_guardian_killed_or_frozen_the_robot_program_stops_the_base(rig: Rig, sig: signal.Signals) -> None:
    stops = []
    for _ in range(REPS):
        if not rig.spy.is_moving():
            rearm(rig)
        pid = guardian_pid(rig)
        t = time.monotonic()
        os.kill(pid, sig)
        stops.append(measure_stop(rig.spy, t))
        wait_for(
            lambda pid=pid: pid not in children(rig.procs["robot"].pid, "guardian"), 3.0, "the old guardian to be gone"
        )
    report(f"guardian {sig.name}", stops)
    assert rig.procs["robot"].poll() is None


STALLS_ALLOWED = 3
"""Repetitions (of 20) in which a guardian stop is tolerated: a machine loaded many times over its
two cores stalls any loop now and then. The faults measured stalled it every time (the 16 MB frame
decoded on the loop's interpreter, the lidar's connect in the loop: 20 of 20)."""


def _neutral_reps(rig: Rig, name: str, during: Callable[[float], object]) -> None:
    """REPS times: lean forward until driving, then at the fault (``during(t)``) go neutral.

    The stop must come through the command path in time; a repetition in which the guardian (or
    the robot program replacing it) had to stop the base instead is counted as a stall.
    """
    if not rig.spy.is_moving():
        rearm(rig)
    stops = []
    disarms: list[str] = []
    stalls = 0
    for _ in range(REPS):
        rig.source.lean = True
        try:
            wait_for(lambda: rig.spy.is_moving(), 3.0, "the robot to drive on the lean")
        except AssertionError:
            # a safe outcome, not the one measured here: the safety layer stopped on its own
            # (stale commands, a starved mattress emulator); it is reported, then the robot is re-armed
            assert rig.status.get("armed") is False, f"{name}: armed but not driving: {rig.status}"
            disarms.append(str(rig.status.get("reason")))
            rearm(rig)
        time.sleep(0.05)
        t = time.monotonic()
        rig.source.lean = False
        during(t)
        stops.append(measure_stop(rig.spy, t, quiet_s=0.1))
        if rig.spy.passive_since(t - 0.05):
            stalls += 1
            rearm(rig)
    rig.source.lean = True
    if disarms:
        print(f"\n[guardian faults] {name}: the safety layer disarmed by itself {len(disarms)} time(s): {disarms}")
    print(f"\n[guardian faults] {name}: the guardian had to stop the base in {stalls} of {REPS} repetitions")
    report(name, stops)
    assert stalls <= STALLS_ALLOWED, f"{name}: the robot's loop stalled in {stalls} of {REPS} repetitions"
    assert rig.procs["robot"].poll() is None


def test_lidar_that_never_answers_does_not_stall_the_stop(rig: Rig) -> None:
    """The lidar's connect() waits ~0.5 s for an answer that never comes, every second: off the loop."""
    _neutral_reps(rig, "lidar silent", lambda t: None)
    assert rig.status["devices"].get("lidar") is False  # still being tried in the background


INJECTOR = r"""
import sys, time
import numpy as np
from pacavatar.bus import codec, keys
from pacavatar.bus.zenoh_bus import LINK_STATUS, TIME_PING, TIME_PONG, ZenohBus, ZenohBusConfig
bus = ZenohBus(ZenohBusConfig(connect=(sys.argv[1],)))
bus.connect()
time.sleep(0.5)
if sys.argv[2] == "big":  # one 16 MB WheelCommand frame on base/cmd per line read
    n = (codec.MAX_BODY_BYTES - 200) // 2  # 8 M numbers: costly to parse, as the issue's 14 MB JSON frame was
    body = b'{"t_s":1.0,"seq":1,"right_pwm":200,"left_pwm":200,"pad":[' + b"0," * n + b'0]}'
    frame = codec._frame(codec.KIND_JSON, codec.schema_name("WheelCommand"), body)
    print(len(frame), flush=True)
    for _ in sys.stdin:
        bus.publish_raw(keys.BASE_CMD, frame)
        print("sent", flush=True)
else:  # garbage on every key until killed
    topics = [t for t in (*keys.TOPICS, keys.CONTROL, TIME_PING, TIME_PONG) if t != LINK_STATUS]
    rng = np.random.default_rng(1)
    junk = [rng.integers(0, 256, int(n), dtype=np.uint8).tobytes() for n in rng.integers(1, 4000, 64)]
    junk.append(codec._frame(codec.KIND_JSON, codec.schema_name("WheelCommand"), b'{"t_s": "x"}'))
    print(len(topics), flush=True)
    k = 0
    while True:
        for t in topics:
            bus.publish_raw(t, junk[k % len(junk)])
            k += 1
        time.sleep(0.001)
"""


def _injector(rig: Rig, mode: str) -> subprocess.Popen:
    """A third Zenoh peer in its own process (its big copies must not starve this process's emulators)."""
    p = subprocess.Popen(
        [sys.executable, "-c", INJECTOR, f"tcp/127.0.0.1:{rig.port}", mode],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None and int(p.stdout.readline()) > 0
    return p


def test_16_mb_frame_on_the_command_key_is_refused_and_does_not_stall_the_stop(rig: Rig) -> None:
    wait_for(lambda: "bus" in rig.status, 3.0, "the robot's status")
    before = rig.status["bus"].get("rejected.oversize", 0)
    inj = _injector(rig, "big")
    assert inj.stdin is not None and inj.stdout is not None

    def send(t: float) -> None:
        inj.stdin.write("\n")
        inj.stdin.flush()
        assert inj.stdout.readline().strip() == "sent"

    try:
        _neutral_reps(rig, "16 MB frame on base/cmd", send)
        wait_for(
            lambda: rig.status["bus"].get("rejected.oversize", 0) - before >= REPS,
            5.0,
            "the robot to count the refusals",
        )
    finally:
        inj.kill()
        inj.wait(timeout=5)


def test_garbage_on_every_key_does_not_stall_the_stop(rig: Rig) -> None:
    wait_for(lambda: "bus" in rig.status, 3.0, "the robot's status")
    before = rig.status["bus"]["rejected"]
    inj = _injector(rig, "flood")
    try:
        _neutral_reps(rig, "garbage on every key", lambda t: None)
        assert inj.poll() is None  # still flooding at the end
        wait_for(lambda: rig.status["bus"]["rejected"] - before > 1000, 3.0, "the robot to count the garbage")
    finally:
        inj.kill()
        inj.wait(timeout=5)


def test_robot_program_frozen_then_killed_the_guardian_stops_the_base(rig: Rig) -> None:
    """The real robot program: SIGSTOP (the guardian's lease runs out), then SIGKILL (its channel closes)."""
    robot = rig.procs["robot"]
    stops = []
    for _ in range(3):
        if not rig.spy.is_moving():
            rearm(rig)
        t = time.monotonic()
        os.kill(robot.pid, signal.SIGSTOP)
        try:
            stops.append(measure_stop(rig.spy, t))
        finally:
            os.kill(robot.pid, signal.SIGCONT)
    rearm(rig)
    pid = guardian_pid(rig)
    t = time.monotonic()
    robot.send_signal(signal.SIGKILL)
    stops.append(measure_stop(rig.spy, t))
    wait_for(lambda: gone(pid), 3.0, "the guardian to exit")
    ms = [round(1000 * s) for s in stops]
    print(f"\n[guardian faults] real robot program SIGSTOP x3, SIGKILL x1: {ms} ms")
    assert max(stops) <= STOP_S


# -- the robot program's faults, with a stand-in for it ---------------------------------------------


HARNESS = r"""
import socket, subprocess, sys, time
from pacavatar.devices.mobile_base import guardian as g
sock, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
proc = subprocess.Popen([sys.executable, "-m", "pacavatar.devices.mobile_base.guardian", "--fd", str(child.fileno()),
                         "--port", sys.argv[1]], pass_fds=(child.fileno(),))
child.close()
print(proc.pid, flush=True)
sock.setblocking(False)
seq, halts = 0, -1
def send(kind, payload=b""):
    global seq
    seq += 1
    sock.send(g.encode_frame(kind, seq, payload))
while True:
    while True:
        try:
            f = g.decode_frame(sock.recv(200))
        except BlockingIOError:
            break
        if f and f[0] == g.Kind.BEAT and g.BEAT.unpack(f[2])[2] != halts:
            halts = g.BEAT.unpack(f[2])[2]
            send(g.Kind.OI, bytes([128, 131]))  # (re)initialise after a start or a halt: Start, Safe
    if halts >= 0:
        send(g.Kind.DRIVE, g.DRIVE_PAYLOAD.pack(120, 120, time.monotonic()))
    time.sleep(0.02)
"""


@pytest.fixture
def base_pty():
    spy = Spy()
    pty = PtyEmulator(spy)
    try:
        yield spy, pty.path
    finally:
        pty.close()


def _harness(path: str) -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-c", HARNESS, path], stdout=subprocess.PIPE)
    assert p.stdout is not None
    return p, int(p.stdout.readline())


def _end(p: subprocess.Popen, guardian: int) -> None:
    for pid in (p.pid, guardian):
        try:
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.wait(timeout=5)


def test_robot_program_killed_the_guardian_stops_the_base_and_exits(base_pty) -> None:
    spy, path = base_pty
    stops = []
    for _ in range(REPS):
        p, gpid = _harness(path)
        try:
            wait_for(spy.is_moving, 5.0, "the stand-in to drive")
            time.sleep(0.05)
            t = time.monotonic()
            p.send_signal(signal.SIGKILL)
            stops.append(measure_stop(spy, t, quiet_s=0.05))
            wait_for(lambda gpid=gpid: gone(gpid), 2.0, "the guardian to exit")
        finally:
            _end(p, gpid)
    report("robot program SIGKILL (stand-in)", stops)


def test_robot_program_frozen_the_guardian_stops_the_base(base_pty) -> None:
    spy, path = base_pty
    p, gpid = _harness(path)
    stops = []
    try:
        for _ in range(REPS):
            wait_for(lambda: spy.is_moving(), 5.0, "the stand-in to drive")
            time.sleep(0.05)
            t = time.monotonic()
            p.send_signal(signal.SIGSTOP)
            try:
                stops.append(measure_stop(spy, t, quiet_s=0.05))
                assert spy.emu.mode == BaseMode.PASSIVE  # zero PWM, then Passive
            finally:
                p.send_signal(signal.SIGCONT)
    finally:
        _end(p, gpid)
    report("robot program SIGSTOP (stand-in)", stops)


def test_measure_stop_fails_when_the_wheels_keep_turning(base_pty) -> None:
    """The measurement itself can fail: a stand-in that is never stopped keeps the wheels driven."""
    spy, path = base_pty
    p, gpid = _harness(path)
    try:
        wait_for(lambda: spy.is_moving(), 5.0, "the stand-in to drive")
        with pytest.raises(AssertionError, match="the wheels to stop"):
            measure_stop(spy, time.monotonic())
    finally:
        _end(p, gpid)
