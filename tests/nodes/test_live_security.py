"""Who can drive the robot (loopback, in-process): authentication, Zenoh access control, the lease.

The robot program runs in a thread of this process on the real Create 2 driver over a pty
emulator. A ``Peer`` is a Zenoh peer that does everything a real operator does (liveliness token,
time probes, the control lease, arm requests, fresh well-sequenced commands), or one thing wrong
on purpose. Without authentication it drives the robot, which shows the intrusion is real; with
usrpwd or mutual TLS and the access control only the operator identity can, and among authorised
operators only the lease holder; every refusal is counted.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from _live import free_port, wait_for
from pacavatar.act.lease import LeaseClaim
from pacavatar.bus import keys
from pacavatar.bus.zenoh_bus import (
    LINK_STATUS,
    TIME_PING,
    TIME_PONG,
    ZenohBus,
    ZenohBusConfig,
)
from pacavatar.devices.mobile_base.create2_emulator import (
    Create2Emulator,
    StandaloneBody,
)
from pacavatar.devices.transport import PtyEmulator
from pacavatar.msgs import WheelCommand
from pacavatar.nodes.live import RobotRunner
from pacavatar.nodes.live_config import LinkConfig, RobotLiveConfig
from pacavatar.security import common_name, make_certificates, write_credentials


class Wheels:
    """The Create 2 emulator, remembering the wheel speeds it was commanded."""

    def __init__(self) -> None:
        self.body = StandaloneBody(time.monotonic)
        self.emu = Create2Emulator(self.body)
        self.moved = threading.Event()
        self.speeds: set[tuple[float, float]] = set()

    def receive(self, data: bytes, t_s: float) -> None:
        self.emu.receive(data, t_s)
        v = tuple(self.body.v_cmd_mmps)
        if any(x != 0.0 for x in v):
            self.moved.set()
            self.speeds.add(v)

    def poll(self, t_s: float) -> bytes:
        return self.emu.poll(t_s)


class RobotThread:
    def __init__(self, link: LinkConfig) -> None:
        self.wheels = Wheels()
        self.pty = PtyEmulator(self.wheels)
        self.runner = RobotRunner(
            RobotLiveConfig(link=link, base=f"create2:{self.pty.path}", lidar="none", camera="none")
        )
        self.sent: list[WheelCommand] = []  # what the safety layer let through to the wheels
        publish = self.runner._publish

        def spy(topic: str, msg: object) -> None:
            if topic == keys.BASE_CMD_SENT and isinstance(msg, WheelCommand) and (msg.right_pwm or msg.left_pwm):
                self.sent.append(msg)
            publish(topic, msg)

        self.runner._publish = spy  # type: ignore[method-assign]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.runner.run, args=(self.stop,), daemon=True)
        self.thread.start()

    def lease(self) -> dict:
        return self.runner.lease.state(self.runner.clock.wall())

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.pty.close()


class Peer:
    """An operator (or an impostor) on the link: time probes, lease, arm, commands."""

    def __init__(self, cfg: ZenohBusConfig, name: str) -> None:
        self.bus = ZenohBus(cfg)
        self.bus.connect()
        self.claim = LeaseClaim(name)
        self.offsets: list[float] = []
        self.status: dict = {}
        self.bus.subscribe(
            TIME_PONG, lambda t, m: self.offsets.append(m["t_robot_s"] - (m["t_op_s"] + time.monotonic()) / 2)
        )
        self.bus.subscribe(LINK_STATUS, lambda t, m: setattr(self, "status", m))
        self.bus.declare_alive("operator")
        self.k = 0

    def robot_now(self) -> float:
        return time.monotonic() + (self.offsets[-1] if self.offsets else 0.0)

    def sync(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self.offsets:
            self.bus.publish(TIME_PING, {"n": 1, "t_op_s": time.monotonic()})
            time.sleep(0.05)
        return bool(self.offsets)

    def holds(self) -> bool:
        return self.claim.holds(self.status.get("lease"))

    def command(self, pwm: int, seq: int | None = None, t_s: float | None = None) -> None:
        self.k += 1
        seq = self.claim.seq_base + self.k if seq is None else seq
        self.bus.publish(
            keys.BASE_CMD,
            WheelCommand(t_s=self.robot_now() if t_s is None else t_s, seq=seq, right_pwm=pwm, left_pwm=pwm),
        )

    def drive(
        self, duration_s: float, pwm: int = 120, until: Callable[[], bool] = lambda: False, takeover: bool = False
    ) -> int:
        """Ask for control, arm and command ``pwm`` at 50 Hz for ``duration_s`` (or until ``until()``)."""
        end = time.monotonic() + duration_s
        n = 0
        next_req = 0.0
        while time.monotonic() < end and not until():
            now = time.monotonic()
            self.bus.publish(TIME_PING, {"n": n, "t_op_s": now})
            if self.offsets:
                if now >= next_req:
                    self.bus.publish(keys.CONTROL, self.claim.request(self.robot_now(), takeover=takeover).to_dict())
                    self.bus.publish(keys.CONTROL, self.claim.arm(self.robot_now()).to_dict())
                    takeover = False
                    next_req = now + 0.25
                self.command(pwm)
                n += 1
            time.sleep(0.02)
        return n

    def close(self) -> None:
        self.bus.close()


def _ep(scheme: str, port: int) -> str:
    return f"{scheme}/127.0.0.1:{port}"


def _none_can_drive(robot: RobotThread, attempts: list[tuple[ZenohBusConfig, str]]) -> None:
    """A peer connecting with each ``cfg`` of ``attempts`` (``what``: how it is wrong) hears nothing
    from the robot and cannot move its wheels. The peers try side by side: each gets its whole
    1.5 s to hear the robot and then tries to drive for 1 s (each one's window, not their sum)."""
    answered: dict[str, bool] = {}

    def attempt(cfg: ZenohBusConfig, what: str) -> None:
        peer = Peer(cfg, "intruder")
        try:
            answered[what] = peer.sync(1.5)
            peer.drive(1.0)
        finally:
            peer.close()

    threads = [threading.Thread(target=attempt, args=a, daemon=True) for a in attempts]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert all(not t.is_alive() for t in threads), "an intruder's peer did not finish"
    assert sorted(answered) == sorted(what for _, what in attempts), answered  # each one tried
    for what, heard in answered.items():
        assert not heard, f"the robot answered a peer with {what}"
    assert not robot.wheels.moved.is_set(), " or ".join(answered)


def _drives(robot: RobotThread, cfg: ZenohBusConfig, name: str = "operator@test") -> None:
    """A peer connecting with ``cfg`` moves the robot's wheels (so a refusal could have failed)."""
    peer = Peer(cfg, name)
    try:
        peer.drive(5.0, until=robot.wheels.moved.is_set)
        assert robot.wheels.moved.is_set()
    finally:
        peer.close()


def test_without_authentication_an_intruder_drives() -> None:
    port = free_port()
    robot = RobotThread(LinkConfig(listen=_ep("tcp", port)))
    try:  # the attack is real when nothing stops it (loopback only)
        _drives(robot, ZenohBusConfig(connect=(_ep("tcp", port),)), "intruder")
    finally:
        robot.close()


def _usrpwd_robot(tmp_path: Path, port: int, peers: str = "") -> tuple[RobotThread, dict[str, str]]:
    creds = tmp_path / "credentials.txt"
    users = write_credentials(creds, names=("robot", "operator", "clinician"))
    pw = tmp_path / "robot.password"
    pw.write_text(users["robot"] + "\n")
    link = LinkConfig(
        listen=_ep("tcp", port), user="robot", password_file=str(pw), credentials_file=str(creds), peers=peers
    )
    return RobotThread(link), users


@pytest.mark.slow
def test_usrpwd_only_the_operator_identity_can_drive(tmp_path: Path) -> None:
    port = free_port()
    robot, users = _usrpwd_robot(tmp_path, port)
    ep = (_ep("tcp", port),)
    try:
        attempts = [
            ({}, "no credentials"),
            ({"user": "operator", "password": "wrong"}, "a wrong password"),
            ({"user": "robot", "password": users["robot"]}, "the robot's own credentials"),
            ({"user": "clinician", "password": users["clinician"]}, "a user not among the robot's peers"),
        ]
        _none_can_drive(robot, [(ZenohBusConfig(connect=ep, **kw), what) for kw, what in attempts])
        assert robot.runner.counters["commands_rx"] == 0 and robot.lease()["counters"]["granted"] == 0
        # the right password does drive it (the test could fail)
        _drives(robot, ZenohBusConfig(connect=ep, user="operator", password=users["operator"]))
    finally:
        robot.close()


@pytest.mark.slow
def test_mutual_tls_only_the_operator_certificate_can_drive(tmp_path: Path) -> None:
    certs = tmp_path / "certs"
    paths = make_certificates(certs)
    other = make_certificates(tmp_path / "other-ca")  # a certificate, but from another CA
    port = free_port()
    robot = RobotThread(LinkConfig(listen=_ep("tls", port), tls_dir=str(certs)))
    ep = (_ep("tls", port),)
    ca = str(paths.ca_cert)
    try:
        attempts = [
            (ZenohBusConfig(connect=ep, tls_root_ca_path=ca), "no client certificate"),
            (
                ZenohBusConfig(
                    connect=ep,
                    tls_root_ca_path=ca,
                    tls_cert_path=str(other.certs["operator"][0]),
                    tls_key_path=str(other.certs["operator"][1]),
                ),
                "another CA",
            ),
            (ZenohBusConfig(connect=(_ep("tcp", port),)), "plain tcp to the TLS port"),
            (
                ZenohBusConfig(
                    connect=ep,
                    tls_root_ca_path=ca,
                    tls_cert_path=str(paths.certs["robot"][0]),
                    tls_key_path=str(paths.certs["robot"][1]),
                ),
                "the robot's own key",
            ),
        ]
        _none_can_drive(robot, attempts)
        assert robot.runner.counters["commands_rx"] == 0
        cert, key = paths.certs["operator"]
        _drives(robot, ZenohBusConfig(connect=ep, tls_root_ca_path=ca, tls_cert_path=str(cert), tls_key_path=str(key)))
    finally:
        robot.close()


@pytest.mark.slow
def test_the_access_control_refuses_a_peer_the_tls_layer_lets_in(tmp_path: Path) -> None:
    """A second client certificate from the same CA (say a clinician's laptop) is a valid TLS
    peer; until the robot names it among its peers, Zenoh's access control drops its puts."""
    certs = tmp_path / "certs"
    paths = make_certificates(certs, operators=("operator", "clinician"))
    port = free_port()
    robot = RobotThread(LinkConfig(listen=_ep("tls", port), tls_dir=str(certs)))
    cert, key = paths.certs["clinician"]
    peer = Peer(
        ZenohBusConfig(
            connect=(_ep("tls", port),),
            tls_root_ca_path=str(paths.ca_cert),
            tls_cert_path=str(cert),
            tls_key_path=str(key),
        ),
        "clinician",
    )
    try:
        assert not peer.sync(2.0)  # its pings do not arrive (and the robot sends it nothing)
        peer.drive(1.0)
        assert not robot.wheels.moved.is_set() and robot.lease()["counters"]["granted"] == 0
        assert common_name("clinician", "avatar") not in str(robot.runner.status())
    finally:
        peer.close()
        robot.close()


@pytest.mark.slow
def test_one_operator_at_a_time_and_the_holder_keeps_control(tmp_path: Path) -> None:
    """Two authorised operators: the first holds the lease; the second, a forged seq and bad time
    stamps from either cannot move the wheels or lock the holder out; a takeover can."""
    port = free_port()
    robot, users = _usrpwd_robot(tmp_path, port, peers="operator,clinician")
    ep = (_ep("tcp", port),)
    alice = Peer(ZenohBusConfig(connect=ep, user="operator", password=users["operator"]), "alice@op-pc")
    bob = Peer(ZenohBusConfig(connect=ep, user="clinician", password=users["clinician"]), "bob@laptop")
    stop = threading.Event()
    try:
        alice.drive(5.0, pwm=100, until=lambda: robot.wheels.moved.is_set() and alice.holds())
        assert robot.wheels.moved.is_set() and alice.holds()
        holder_thread = threading.Thread(target=lambda: alice.drive(30.0, pwm=100, until=stop.is_set), daemon=True)
        holder_thread.start()
        assert bob.sync(2.0)
        # the second operator asks, arms and drives at full speed: refused, and told who holds control
        bob.drive(1.0, pwm=-200)
        wait_for(lambda: bool(bob.status.get("lease")), 2.0, "the robot's status")
        lease = bob.status["lease"]
        assert lease["holder"] == "alice@op-pc" and not bob.holds()
        c = robot.lease()["counters"]
        assert c["held"] >= 1 and c["arm_not_holder"] >= 1 and c["not_holder"] >= 20
        # a forged sequence number far ahead, from the second operator or in the holder's own name
        for seq in (2**62, 2**63 - 1, alice.claim.seq_base + 2**40, alice.claim.seq_base + 2**40 - 1):
            bob.command(-200, seq=seq)
        time.sleep(0.2)
        # time stamps: NaN, far future, the past (a replay), just beyond the window
        now = bob.robot_now()
        for t in (math.nan, math.inf, now + 3600.0, now + 0.5, now - 5.0, now - 0.5):
            bob.command(-200, t_s=t)
        time.sleep(0.3)
        c = robot.lease()["counters"]
        assert c["time_nan"] >= 2 and c["time_future"] >= 2 and c["time_past"] >= 2, c
        # the holder still drives: its commands are accepted after all that
        n0 = c["accepted"]
        wait_for(lambda: robot.lease()["counters"]["accepted"] > n0 + 20, 3.0, "the holder's commands")
        assert robot.runner.node.safety.state.armed and alice.holds()
        assert all(m.right_pwm > 0 for m in robot.sent), "a refused operator's command reached the wheels"
        assert robot.lease()["holder"] == "alice@op-pc"
        # the refusals were logged as events with the holder's name
        assert robot.lease()["last_refusal"] is not None
        # the clinician takes over: the holder is cut off, the robot stops and waits for a new arm
        bob.bus.publish(keys.CONTROL, bob.claim.request(bob.robot_now(), takeover=True).to_dict())
        wait_for(bob.holds, 3.0, "the takeover")
        safety = robot.runner.node.safety.state
        assert robot.lease()["counters"]["taken_over"] == 1
        assert not safety.armed and safety.reason == "control taken over by bob@laptop from alice@op-pc"
        refused = robot.lease()["counters"]["not_holder"]
        wait_for(
            lambda: robot.lease()["counters"]["not_holder"] > refused + 10, 3.0, "the old holder's commands refused"
        )
        assert not robot.runner.node.safety.state.armed  # the old holder's arm requests are refused too
        n_sent = len(robot.sent)
        bob.drive(3.0, pwm=60, until=lambda: len(robot.sent) > n_sent + 5)
        assert robot.runner.node.safety.state.armed and all(m.right_pwm == 60 for m in robot.sent[n_sent:])
    finally:
        stop.set()
        alice.close()
        bob.close()
        robot.close()


@pytest.mark.slow
def test_two_operator_programs_over_mutual_tls_one_drives_the_other_is_told_and_takes_over(tmp_path: Path) -> None:
    """The real operator program twice (threads, simulated patient) against the robot over mTLS
    with the access control: the first one holds control and drives; the second, started later
    with an authorised certificate of its own, is told who holds control and does not take over
    silently; its display's TAKE OVER does, and the robot stops."""
    import json

    from pacavatar.nodes.live import OperatorRunner
    from pacavatar.nodes.live_config import OperatorLiveConfig

    certs = tmp_path / "certs"
    make_certificates(certs, operators=("operator", "clinician"))
    calib = tmp_path / "calibration.json"
    calib.write_text(json.dumps({"mat": {"offsets": [0.0] * 16}, "operator": {"dead_zone": 0.05}}))
    port = free_port()
    robot = RobotThread(LinkConfig(listen=_ep("tls", port), tls_dir=str(certs), peers="operator,clinician"))

    def operator(identity: str, name: str, arm: bool) -> tuple[OperatorRunner, threading.Event, threading.Thread]:
        link = LinkConfig(connect=_ep("tls", port), tls_dir=str(certs), identity=identity)
        runner = OperatorRunner(
            OperatorLiveConfig(link=link, calibration_file=str(calib), arm_on_start=arm, http="", operator_name=name)
        )
        runner.build()
        stop = threading.Event()
        th = threading.Thread(target=runner.run, args=(stop,), daemon=True)
        th.start()
        return runner, stop, th

    first = second = None
    try:
        first = operator("operator", "patient-pc", arm=True)
        wait_for(lambda: robot.wheels.moved.is_set() and first[0].holds_control(), 25.0, "the first operator to drive")
        second = operator("clinician", "clinician-laptop", arm=False)
        wait_for(
            lambda: second[0].status()["control"]["holder"] == "patient-pc",
            10.0,
            "the second operator to see the holder",
        )
        time.sleep(1.0)
        st2 = second[0].status()
        assert not st2["control"]["mine"] and st2["counters"]["commands_not_holder"] > 10
        assert first[0].holds_control() and robot.runner.node.safety.state.armed
        assert robot.lease()["counters"]["taken_over"] == 0
        # the clinician's TAKE OVER on the second program's display
        second[0].request_takeover()
        wait_for(lambda: second[0].holds_control(), 5.0, "the takeover")
        wait_for(lambda: not first[0].holds_control(), 3.0, "the first operator to learn it lost control")
        assert not robot.runner.node.safety.state.armed
        assert robot.runner.node.safety.state.reason == "control taken over by clinician-laptop from patient-pc"
        assert first[0].status()["control"]["holder"] == "clinician-laptop"
    finally:
        for op in (first, second):
            if op is not None:
                op[1].set()
                op[2].join(timeout=10)
        robot.close()
