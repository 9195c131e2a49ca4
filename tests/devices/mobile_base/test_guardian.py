"""The base guardian: its channel frames, its opcode filter, its lease, and GuardedBase's conformance.

The process tests drive the guardian directly through a socket pair (this test standing in for the
robot program) against the Create 2 emulator on a pseudo-terminal; what the wheels were told is
read on the emulator's side.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest

from _fakes import WheelSpy
from pacavatar.devices.mobile_base import create2_codec as oi
from pacavatar.devices.mobile_base import guardian as g
from pacavatar.devices.mobile_base.check import check_mobile_base
from pacavatar.devices.mobile_base.create2_emulator import (
    Create2Emulator,
    StandaloneBody,
)
from pacavatar.devices.mobile_base.guarded import GuardedBase
from pacavatar.devices.transport import PtyEmulator
from pacavatar.msgs import BaseMode

# -- frames and the opcode filter -------------------------------------------------------------


def test_frame_round_trip_and_every_damage_is_refused() -> None:
    f = g.encode_frame(g.Kind.DRIVE, 7, g.DRIVE_PAYLOAD.pack(120, -80, 1.5))
    assert len(f) == g.FRAME_BYTES == 112
    kind, seq, payload = g.decode_frame(f)
    assert (kind, seq, g.DRIVE_PAYLOAD.unpack(payload)) == (g.Kind.DRIVE, 7, (120, -80, 1.5))
    for i in range(len(f)):  # any single flipped bit anywhere is caught (CRC-32)
        bad = bytearray(f)
        bad[i] ^= 0x10
        assert g.decode_frame(bytes(bad)) is None
    assert g.decode_frame(f[:-1]) is None and g.decode_frame(f + b"\0") is None
    with pytest.raises(ValueError):
        g.encode_frame(g.Kind.OI, 1, bytes(97))


def test_the_opcode_table_is_the_codecs_and_holds_no_motion() -> None:
    for op, n in g.OI_ALLOWED.items():
        assert oi.COMMAND_DATA_BYTES[op] == n, oi.Opcode(op).name
    motion = {
        oi.Opcode.DRIVE,
        oi.Opcode.DRIVE_DIRECT,
        oi.Opcode.DRIVE_PWM,
        oi.Opcode.MOTORS,
        oi.Opcode.PWM_MOTORS,
        oi.Opcode.SPOT,
        oi.Opcode.CLEAN,
        oi.Opcode.MAX,
        oi.Opcode.SEEK_DOCK,
        oi.Opcode.BUTTONS,
        oi.Opcode.SCHEDULE,
        oi.Opcode.RESET,
        oi.Opcode.BAUD,
        oi.Opcode.POWER,
    }
    assert not motion & set(g.OI_ALLOWED)


def test_split_oi_takes_whole_allowed_commands_only() -> None:
    init = bytes([oi.Opcode.START, oi.Opcode.SAFE]) + oi.encode_stream([100]) + oi.encode_song(4, [(72, 16)])
    assert g.split_oi(init) == [b"\x80", b"\x83", oi.encode_stream([100]), oi.encode_song(4, [(72, 16)])]
    assert g.split_oi(bytes([oi.Opcode.START]) + oi.encode_drive(200, 32767)) is None  # Drive hidden behind a Start
    assert g.split_oi(oi.encode_drive_pwm(100, 100)) is None  # motion only through DRIVE frames
    assert g.split_oi(oi.encode_stream([100])[:-1]) is None  # truncated
    assert g.split_oi(bytes([oi.Opcode.CLEAN])) is None


# -- the process, driven by this test ------------------------------------------------------------


def guardian_argv(fd: int, port: str, *options: str) -> list[str]:
    """The command line of a guardian process on socket ``fd`` and serial port ``port``."""
    return [sys.executable, "-m", "pacavatar.devices.mobile_base.guardian", "--fd", str(fd), "--port", port, *options]


class Harness:
    """This test as the robot program: one socket pair, one guardian process."""

    def __init__(self, port: str, timeout_ms: float = 150.0) -> None:
        self.sock, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.proc = subprocess.Popen(
            guardian_argv(child.fileno(), port, "--command-timeout-ms", str(timeout_ms)), pass_fds=(child.fileno(),)
        )
        child.close()
        self.seq = 0
        self.beats: list[tuple] = []
        assert self.wait_for(g.Kind.HELLO, 5.0) is not None

    def send(self, kind: int, payload: bytes = b"", seq: int | None = None) -> None:
        self.seq = self.seq + 1 if seq is None else seq
        self.sock.send(g.encode_frame(kind, self.seq, payload))

    def drive(self, right: int, left: int) -> None:
        self.send(g.Kind.DRIVE, g.DRIVE_PAYLOAD.pack(right, left, time.monotonic()))

    def wait_for(self, kind: int, timeout_s: float) -> bytes | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.sock.settimeout(max(0.001, end - time.monotonic()))
            try:
                data = self.sock.recv(200)
            except TimeoutError:
                return None
            got = g.decode_frame(data)
            if got is not None and got[0] == g.Kind.BEAT:
                self.beats.append(g.BEAT.unpack(got[2]))
            if got is not None and got[0] == kind:
                return got[2]
        return None

    def last_beat(self) -> tuple:
        """The newest heartbeat: what is queued is read first, then one sent after now."""
        self.sock.setblocking(False)
        while True:
            try:
                self.sock.recv(200)
            except BlockingIOError:
                break
        self.beats.clear()
        assert self.wait_for(g.Kind.BEAT, 1.0) is not None
        return self.beats[-1]

    def close(self) -> None:
        self.sock.close()
        self.proc.wait(timeout=5)


@pytest.fixture
def wheels():
    w = WheelSpy()
    pty = PtyEmulator(w)
    try:
        yield w, pty.path
    finally:
        pty.close()


def _drive_until_moving(h: Harness, w: WheelSpy, pwm: int = 120) -> None:
    h.send(g.Kind.OI, bytes([oi.Opcode.START, oi.Opcode.SAFE]))
    end = time.monotonic() + 3.0
    while not w.is_moving() and time.monotonic() < end:
        h.drive(pwm, pwm)
        time.sleep(0.02)
    assert w.is_moving() and w.emu.mode == BaseMode.SAFE


def test_no_command_for_the_lease_stops_the_base_and_motion_waits_for_safe(wheels) -> None:
    w, path = wheels
    h = Harness(path)
    try:
        _drive_until_moving(h, w)
        t_last = time.monotonic()
        h.drive(120, 120)
        time.sleep(0.4)
        stop = w.stopped_after(t_last)
        assert stop is not None and 0.1 <= stop - t_last <= 0.3, stop and stop - t_last
        assert w.emu.mode == BaseMode.PASSIVE  # zero PWM, then Start
        beat = h.last_beat()
        assert beat[1] & 1 and beat[2] == 1  # halted, one halt
        t = time.monotonic()
        for _ in range(5):  # fresh drives are refused until the robot program sends Safe again
            h.drive(120, 120)
            time.sleep(0.02)
        assert not w.moving_since(t) and h.last_beat()[4] >= 5
        _drive_until_moving(h, w)
        t = time.monotonic()
        for _ in range(10):  # keep-alives hold the lease without new drives
            h.send(g.Kind.KEEP, g.KEEP_PAYLOAD.pack(time.monotonic()))
            time.sleep(0.04)
        assert w.is_moving() and w.stopped_after(t) is None
    finally:
        h.close()


def test_damaged_replayed_and_stale_frames_move_nothing(wheels) -> None:
    w, path = wheels
    h = Harness(path)
    try:
        h.send(g.Kind.OI, bytes([oi.Opcode.START, oi.Opcode.SAFE]))
        time.sleep(0.05)
        good = g.encode_frame(g.Kind.DRIVE, 100, g.DRIVE_PAYLOAD.pack(200, 200, time.monotonic()))
        bad = bytearray(good)
        bad[13] ^= 1
        h.sock.send(bytes(bad))  # CRC fails
        h.send(g.Kind.DRIVE, g.DRIVE_PAYLOAD.pack(200, 200, time.monotonic() - 1.0))  # sent 1 s ago
        h.send(g.Kind.OI, oi.encode_drive(300, 32767))  # motion in an OI frame
        h.send(g.Kind.DRIVE, g.DRIVE_PAYLOAD.pack(0, 0, time.monotonic()), seq=50)
        h.send(g.Kind.DRIVE, g.DRIVE_PAYLOAD.pack(200, 200, time.monotonic()), seq=50)  # replayed seq
        time.sleep(0.1)
        assert not w.moving_since(0.0)
        beat = h.last_beat()
        assert beat[5] >= 2 and beat[4] >= 2  # bad frames (CRC, replay); refused (stale, OI Drive)
    finally:
        h.close()


def test_robot_program_gone_or_guardian_terminated_stops_the_base(wheels) -> None:
    w, path = wheels
    h = Harness(path, timeout_ms=250.0)
    _drive_until_moving(h, w)
    t = time.monotonic()
    h.sock.close()  # what a SIGKILL of the robot program does to the channel
    assert h.proc.wait(timeout=2) == 0
    stop = w.stopped_after(t)
    assert stop is not None and stop - t < 0.1 and w.emu.mode == BaseMode.PASSIVE
    h = Harness(path, timeout_ms=250.0)
    try:
        _drive_until_moving(h, w)
        t = time.monotonic()
        h.proc.send_signal(signal.SIGTERM)
        assert h.proc.wait(timeout=2) == 0
        stop = w.stopped_after(t)
        assert stop is not None and stop - t < 0.1 and w.emu.mode == BaseMode.PASSIVE
    finally:
        h.sock.close()


def test_a_guardian_that_cannot_open_the_port_says_so_and_exits_3(tmp_path) -> None:
    sock, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    p = subprocess.run(
        guardian_argv(child.fileno(), str(tmp_path / "nope")),
        pass_fds=(child.fileno(),),
        capture_output=True,
        timeout=10,
        check=False,
    )
    child.close()
    assert p.returncode == 3 and b"cannot open" in p.stderr
    got = g.decode_frame(sock.recv(200))
    assert got is not None and got[0] == g.Kind.LOST
    sock.close()


# -- the robot program's side --------------------------------------------------------------------


def test_guarded_base_conforms_over_a_pty() -> None:
    body = StandaloneBody(time.monotonic)
    with PtyEmulator(Create2Emulator(body)) as pty:
        base = GuardedBase(pty.path)
        report = check_mobile_base(base, time.sleep, drive_s=0.3, settle_s=0.3)
        assert pty.error is None
        assert base.link.pid is None  # disconnect() ended the guardian
    assert report["states"] > 60 and report["right_only_counts"][1] == 0
    assert base.stats()["guardian_starts"] == 1 and base.stats()["guardian_losses"] == 0


def test_guarded_base_replaces_a_killed_guardian_and_reports_a_lost_port() -> None:
    w = WheelSpy()
    with PtyEmulator(w) as pty:
        base = GuardedBase(pty.path)
        base.connect()
        try:
            from pacavatar.msgs import WheelCommand

            seq = 0
            for _ in range(10):
                base.read()
                seq += 1
                base.drive_pwm(WheelCommand(time.monotonic(), seq, 100, 100))
                time.sleep(0.02)
            assert w.is_moving()
            first = base.link.pid
            t = time.monotonic()
            os.kill(first, signal.SIGKILL)
            end = time.monotonic() + 10.0  # a new guardian (0.2 s backoff, a Python start) on a loaded machine
            kinds: list[str] = []
            while time.monotonic() < end and "base.reconnected" not in kinds:
                base.read()
                seq += 1
                base.drive_pwm(WheelCommand(time.monotonic(), seq, 0, 0))
                kinds += [e.kind for e in base.events()]
                time.sleep(0.02)
            stop = w.stopped_after(t)
            assert stop is not None and stop - t < 0.3
            assert {"base.guardian_lost", "base.port_lost", "base.reconnected"} <= set(kinds)
            assert base.link.pid not in (None, first) and base.stats()["direct_stops"] == 1
            assert struct.calcsize("<hhd") == g.DRIVE_PAYLOAD.size
        finally:
            base.disconnect()
