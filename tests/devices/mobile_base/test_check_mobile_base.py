"""check_mobile_base on every MobileBase we ship, and on broken ones it must reject."""

from __future__ import annotations

import dataclasses
import time

import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.mobile_base.check import ConformanceError, check_mobile_base
from pacavatar.devices.mobile_base.create2 import Create2Base
from pacavatar.devices.mobile_base.create2_emulator import Create2Emulator, StandaloneBody
from pacavatar.devices.mobile_base.sim import SimMobileBase
from pacavatar.devices.transport import MemoryPort, PtyEmulator
from pacavatar.msgs import BaseState, WheelCommand


def test_sim_mobile_base_conforms() -> None:
    clock = SimClock()
    report = check_mobile_base(SimMobileBase(StandaloneBody(clock.now), clock), clock.advance)
    assert report["rate_hz"] == pytest.approx(66.7, abs=4)


def test_create2_over_memory_port_conforms() -> None:
    clock = SimClock()
    emu = Create2Emulator(StandaloneBody(clock.now))
    base = Create2Base(MemoryPort(emu, clock.now), clock=clock.now)
    report = check_mobile_base(base, clock.advance)
    assert report["rate_hz"] == pytest.approx(66.7, abs=1)
    assert report["right_only_counts"][1] == 0


def test_create2_over_pty_conforms() -> None:
    body = StandaloneBody(time.monotonic)
    with PtyEmulator(Create2Emulator(body)) as pty:
        report = check_mobile_base(Create2Base(pty.path), time.sleep, drive_s=0.3, settle_s=0.3)
        assert pty.error is None
    assert report["states"] > 60


# --- broken implementations the checker must catch -------------------------------------------


class SwappedWheels(SimMobileBase):
    def drive_pwm(self, cmd: WheelCommand) -> WheelCommand:
        super().drive_pwm(WheelCommand(cmd.t_s, cmd.seq, cmd.left_pwm, cmd.right_pwm))
        return WheelCommand(cmd.t_s, cmd.seq, max(-255, min(255, cmd.right_pwm)), max(-255, min(255, cmd.left_pwm)))


class NoClamp(SimMobileBase):
    def drive_pwm(self, cmd: WheelCommand) -> WheelCommand:
        super().drive_pwm(cmd)
        return cmd


class TimeGoesBack(SimMobileBase):
    def read(self) -> list[BaseState]:
        return [dataclasses.replace(s, t_s=-s.t_s) for s in super().read()]


class ShrinkingStats(SimMobileBase):
    calls = 0

    def stats(self) -> dict[str, int]:
        self.calls += 1
        return {"frames_ok": 100 - self.calls}


class StopDoesNothing(SimMobileBase):
    def stop(self) -> None:
        pass


@pytest.mark.parametrize(
    ("cls", "rule"),
    [
        (SwappedWheels, "right"),
        (NoClamp, "expected (255, -255)"),
        (TimeGoesBack, "backwards"),
        (ShrinkingStats, "went down"),
        (StopDoesNothing, "stop()"),
    ],
)
def test_checker_rejects_broken_bases(cls, rule: str) -> None:
    clock = SimClock()
    base = cls(StandaloneBody(clock.now), clock)
    with pytest.raises(ConformanceError, match=rule.replace("(", r"\(").replace(")", r"\)")):
        check_mobile_base(base, clock.advance)
    assert not base.connected  # the checker disconnects even when a rule fails
