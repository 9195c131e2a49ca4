"""The faster Create 2 path gives what the one of 3c207df gave: frame bytes, states, events, counters.

The shortcuts (group 100 packed as it is, the Drive PWM branch first, no state_events call when
nothing can have happened, the drive command packed once, odometry inline) are compared with the
general code they skip: the encoder's own general path, the emulator with its shortcut switched off,
and the old driver and odometry methods copied here.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.mobile_base import create2_codec as oi
from pacavatar.devices.mobile_base import create2_emulator
from pacavatar.devices.mobile_base.create2 import Create2Base, Create2Config, state_events
from pacavatar.devices.mobile_base.create2_emulator import Create2Emulator, StandaloneBody
from pacavatar.devices.transport import MemoryPort
from pacavatar.msgs import BaseMode, Odometry, WheelCommand
from pacavatar.perceive.odometry import EncoderOdometry, wrap_int16


def _general_encode(enc: oi.FrameEncoder, values) -> bytes:
    whole = enc._whole
    enc._whole = False
    try:
        return enc.encode(values)
    finally:
        enc._whole = whole


def _random_record(rng: np.random.Generator, kind: int) -> list:
    values: list = [int(v) for v in rng.integers(0, 256, 52)]
    for k in rng.choice(52, int(rng.integers(0, 6)), replace=False):
        if kind == 1:
            values[k] = None
        elif kind == 2:
            values[k] = int(rng.integers(-100_000, 100_000))  # out of the packet's range: saturated
        elif kind == 3:
            values[k] = float(rng.choice([0.0, 3.0, -7.5]))
        elif kind == 4:
            values[k] = bool(rng.integers(0, 2))
        elif kind == 5:
            values[k] = np.int64(rng.integers(0, 3))
    return values


LISTS = [(100,), (7, 35), oi.expand_ids([100]), (6, 101), (7, 9, 10, 11, 12, 35, 43, 44, 22, 25)]


@pytest.mark.parametrize("ids", LISTS)
def test_frame_encoder_gives_the_general_paths_bytes(ids):
    enc = oi.FrameEncoder(ids)
    assert enc._whole == (tuple(ids) == (100,))
    rng = np.random.default_rng(len(ids))
    for i in range(3000):
        values = _random_record(rng, i % 6)
        want = _general_encode(enc, values)
        assert enc.encode(values) == want
        assert enc.encode(tuple.__new__(oi.Create2Sensors, values)) == want
        assert sum(want) & 0xFF == 0
    with pytest.raises(IndexError):
        enc.encode([0] * 10)  # a short record fails as before


def test_drive_pwm_packing_is_the_clamping_one():
    for right in [-300, -256, -255, -1, 0, 1, 254, 255, 256, 1000, 3.4, -3.6, True, np.int64(7), np.float64(-255.6)]:
        r, left = oi.clamp_pwm(right), oi.clamp_pwm(-right)
        assert oi.encode_drive_pwm_clamped(r, left) == oi.encode_drive_pwm(right, -right)


class OldCreate2Base(Create2Base):
    def _observe(self, st, rec) -> None:
        prev = self._last
        if prev is not None:
            for kind, detail, data in state_events(prev, st, rec.charging_sources or 0, self._initialising):
                self._emit(st.t_s, kind, detail, **data)
        self._last = st
        self._last_sensors = rec

    def drive_pwm(self, cmd: WheelCommand) -> WheelCommand:
        right, left = oi.clamp_pwm(cmd.right_pwm), oi.clamp_pwm(cmd.left_pwm)
        sent = cmd if (right, left) == (cmd.right_pwm, cmd.left_pwm) else WheelCommand(cmd.t_s, cmd.seq, right, left)
        self._send(oi.encode_drive_pwm(right, left), motion=(right, left) != (0, 0))
        return sent


class OldOdometry(EncoderOdometry):
    def update(self, left_counts: int, right_counts: int, t_s: float) -> Odometry:
        if self._left is None or self._right is None:
            self._left, self._right, self.t_s = left_counts, right_counts, t_s
            self._history.clear()
            self._history.append((t_s, self._path_m, self._heading_rad))
            return self.odometry()
        d_left_mm = wrap_int16(left_counts - self._left) * self.mm_per_count
        d_right_mm = wrap_int16(right_counts - self._right) * self.mm_per_count
        d_m = 0.5 * (d_right_mm + d_left_mm) / 1000.0
        d_theta = (d_right_mm - d_left_mm) / self.wheel_base_mm
        mid = self.theta_rad + 0.5 * d_theta
        self.x_m += d_m * math.cos(mid)
        self.y_m += d_m * math.sin(mid)
        theta = self.theta_rad + d_theta
        if theta > math.pi:
            theta -= 2.0 * math.pi
        elif theta <= -math.pi:
            theta += 2.0 * math.pi
        self.theta_rad = theta
        self._path_m += d_m
        self._heading_rad += d_theta
        self._left, self._right, self.t_s = left_counts, right_counts, t_s
        hist = self._history
        hist.append((t_s, self._path_m, self._heading_rad))
        while len(hist) > 2 and hist[1][0] <= t_s - self.velocity_window_s:
            hist.popleft()
        t0, s0, h0 = hist[0]
        if t_s > t0:
            self.v_mps = (self._path_m - s0) / (t_s - t0)
            self.omega_radps = (self._heading_rad - h0) / (t_s - t0)
        return self.odometry()


def _session(old: bool, seed: int, monkeypatch) -> list:
    """A base driven for 60 s of random PWM with bumps, cliffs, wheel drops, mode changes,
    flipped bits, dropped bytes and garbage; everything it produced."""
    if old:
        monkeypatch.setattr(create2_emulator, "_DRIVE_PWM", -1)  # the emulator's Drive PWM shortcut off
    else:
        monkeypatch.undo()
    clock = SimClock(1.0)
    body = StandaloneBody(clock.now)
    emu = Create2Emulator(body)
    port = MemoryPort(emu, clock.now)
    base = (OldCreate2Base if old else Create2Base)(port, Create2Config(), clock=clock.now)
    odo = OldOdometry() if old else EncoderOdometry()
    base.connect()
    plan = np.random.default_rng(seed)
    out = []
    for k in range(1800):
        r = plan.random()
        if r < 0.01:
            fault = str(plan.choice(["bump_left", "bump_right", "cliff_front_left", "wheel_drop_left"]))
            body.set_faults(**{fault: True})
        elif r < 0.03:
            body.set_faults()
        elif r < 0.035:
            port.write(bytes([oi.Opcode.SAFE if plan.random() < 0.5 else oi.Opcode.FULL]))
        elif r < 0.037:
            port.write(bytes([oi.Opcode.START]))  # Passive: the Drive PWM commands are ignored
        elif r < 0.045:
            emu.flip_bit(int(plan.integers(0, 200)), int(plan.integers(0, 8)))
        elif r < 0.05:
            emu.drop_bytes(int(plan.integers(0, 200)), int(plan.integers(1, 90)))
        elif r < 0.055:
            emu.inject(bytes(plan.integers(0, 256, int(plan.integers(1, 100)), dtype=np.uint8)))
        clock.advance(float(plan.choice([0.02, 0.02, 0.02, 0.005, 0.047])))
        states = base.read()
        odom = [odo.update(s.left_encoder, s.right_encoder, s.t_s) for s in states]
        pwm = plan.choice([0, 1, -1, 120, -255, 255, 256, -300, 99.6])
        sent = base.drive_pwm(WheelCommand(clock.now(), k, pwm, -pwm if k % 3 else 0))
        out.append((states, odom, sent, base.events()))
    out.append((base.stats(), emu.stats(), emu.mode, emu.safety_trips, emu.commands_ignored, body.x_m, body.y_m))
    return out


def test_create2_path_gives_the_old_states_events_and_counters(monkeypatch):
    for seed in (0, 1):
        old, new = _session(True, seed, monkeypatch), _session(False, seed, monkeypatch)
        for k, (a, b) in enumerate(zip(old, new)):
            assert repr(a) == repr(b), k
        kinds = {e.kind for _, _, _, events in new[:-1] for e in events}
        assert {"base.bump", "base.cliff", "base.wheel_drop", "base.mode_fell_to_passive"} <= kinds, kinds
        stats = new[-1][0]
        assert stats["frames_dropped"] > 0 and stats["frames_ok"] > 1500 and stats["commands_while_passive"] > 0
        assert new[-1][4] > 0  # Drive PWM in Passive was ignored by the emulator, as before


def test_the_emulator_shortcut_is_taken_only_in_safe_and_full(monkeypatch):
    clock = SimClock()
    emu = Create2Emulator(StandaloneBody(clock.now))
    seen = []
    monkeypatch.setattr(emu.body, "drive_pwm", lambda r, lft: seen.append((emu.mode, r, lft)))
    for mode_op in (oi.Opcode.START, oi.Opcode.SAFE, oi.Opcode.FULL):
        emu.receive(bytes([mode_op]) + struct.pack(">Bhh", oi.Opcode.DRIVE_PWM, 300, -7), clock.now())
    assert seen == [(BaseMode.PASSIVE, 0, 0), (BaseMode.SAFE, 255, -7), (BaseMode.FULL, 255, -7)]  # Start stops
    assert emu.commands_ignored == 1
