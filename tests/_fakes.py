"""Fakes shared by the tests: one way to build each stand-in (``from _fakes import ...``; ``tests/``
is on the path by ``pythonpath`` in pyproject.toml's pytest section).

- ``base_state``: a mobile base report (``msgs.BaseState``) of a Create 2 at rest in SAFE mode;
- ``RampSource`` / ``ramp_counts``: a mattress whose counts tell the time;
- ``OneFrameMat``: a mattress that always reads one frame, pressure on its front-right sensor;
- ``WheelSpy``: a Create 2 (its emulator) that logs when its wheels were told to move;
- ``SlowDevice``: a device whose ``connect()`` is slow and fails a few times first.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from pacavatar.devices.base import Device, DeviceTimeout
from pacavatar.devices.mobile_base.create2_emulator import Create2Emulator, StandaloneBody
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.msgs import BaseMode, BaseState, PressureFrame

__all__ = ["base_state", "RampSource", "ramp_counts", "OneFrameMat", "WheelSpy", "SlowDevice"]


def base_state(t_s: float, **changes: Any) -> BaseState:
    """A Create 2 report at ``t_s``: SAFE mode, no bump, wheel drop or cliff, encoders at 0,
    15.2 V, -300 mA, battery half charged (1348 of 2696 mAh); ``changes`` replace fields."""
    fields: dict[str, Any] = dict(
        t_s=t_s,
        mode=int(BaseMode.SAFE),
        bump_left=False,
        bump_right=False,
        wheel_drop_left=False,
        wheel_drop_right=False,
        cliffs=(False, False, False, False),
        left_encoder=0,
        right_encoder=0,
        voltage_mv=15200,
        current_ma=-300,
        battery_charge_mah=1348,
        battery_capacity_mah=2696,
    )
    fields.update(changes)
    return BaseState(**fields)


class RampSource:
    """Counts that tell the time: channel k at t reads (k * 250 + round(t * 1000)) % 4096."""

    def counts(self, t_s: float) -> np.ndarray:
        return ((np.arange(16) * 250 + round(t_s * 1000)) % 4096).astype(np.uint16)


def ramp_counts(t_s: float) -> np.ndarray:
    """``RampSource().counts(t_s)``."""
    return RampSource().counts(t_s)


class OneFrameMat(PressureMat):
    """Front-right pressure only (sensor 3 at 2000 counts): the CoG sits at (+0.225, +0.225) m."""

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def read(self) -> list[PressureFrame]:
        c = np.zeros(16, dtype=np.uint16)
        c[3] = 2000
        return [PressureFrame(t_s=1.0, seq=1, counts=c)]


class WheelSpy:
    """The Create 2 emulator on the wall clock, as a ``PtyEmulator`` device: logs (time, wheels
    commanded to move) after each write it receives."""

    def __init__(self) -> None:
        self.body = StandaloneBody(time.monotonic)
        self.emu = Create2Emulator(self.body)
        self.log: list[tuple[float, bool]] = []
        self.lock = threading.Lock()

    def receive(self, data: bytes, t_s: float) -> None:
        self.emu.receive(data, t_s)
        moving = any(v != 0.0 for v in self.body.v_cmd_mmps)
        with self.lock:
            self.log.append((t_s, moving))

    def poll(self, t_s: float) -> bytes:
        return self.emu.poll(t_s)

    def is_moving(self) -> bool:
        """The wheels were told to move by the last write."""
        with self.lock:
            return bool(self.log) and self.log[-1][1]

    def moving_since(self, t0: float) -> bool:
        """Some write at or after ``t0`` told the wheels to move."""
        with self.lock:
            return any(m for t, m in self.log if t >= t0)

    def last_moving_after(self, t0: float) -> float | None:
        """The time of the last write at or after ``t0`` that told the wheels to move."""
        with self.lock:
            ts = [t for t, m in self.log if m and t >= t0]
        return ts[-1] if ts else None

    def stopped_after(self, t0: float) -> float | None:
        """The time of the first write at or after ``t0`` that stopped the wheels."""
        with self.lock:
            return next((t for t, m in self.log if t >= t0 and not m), None)


class SlowDevice(Device):
    """``connect()`` takes ``delay_s`` and fails (``DeviceTimeout``) ``fails`` times first; counts its
    calls (``connects``) and records the threads it ran on (``threads``)."""

    def __init__(self, delay_s: float, fails: int = 0) -> None:
        super().__init__()
        self.delay_s = delay_s
        self.fails = fails
        self.connects = 0
        self.threads: set[str] = set()

    def connect(self) -> None:
        self.connects += 1
        self.threads.add(threading.current_thread().name)
        time.sleep(self.delay_s)
        if self.fails > 0:
            self.fails -= 1
            raise DeviceTimeout("no answer")

    def disconnect(self) -> None:
        pass
