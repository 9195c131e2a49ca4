"""The physical side of a Create 2, as an emulator or a simulated base sees it.

The simulated world implements ``Create2Body``; the byte-exact emulator
(``create2_emulator.py``) and the direct simulated base (``sim.py``) both drive it. The Open
Interface state (modes, streams, songs, requested velocities) lives in the emulator, not here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

__all__ = ["Create2Body", "Create2Physical"]


@dataclass(frozen=True, slots=True)
class Create2Physical:
    """What the robot's hardware senses right now (values in the units of the OI packets)."""

    bump_left: bool = False
    bump_right: bool = False
    wheel_drop_left: bool = False
    wheel_drop_right: bool = False
    cliff_left: bool = False
    cliff_front_left: bool = False
    cliff_front_right: bool = False
    cliff_right: bool = False
    cliff_signals: tuple[int, int, int, int] = (2800, 2800, 2800, 2800)  # L, FL, FR, R (0..4095)
    left_encoder_counts: int = 0  # cumulative, unwrapped; the OI reports them as int16
    right_encoder_counts: int = 0
    voltage_mv: int = 16000
    current_ma: int = -800  # negative while discharging
    temperature_c: int = 25
    battery_charge_mah: int = 2500
    battery_capacity_mah: int = 2696
    charging_state: int = 0
    charging_sources: int = 0
    left_motor_current_ma: int = 0
    right_motor_current_ma: int = 0
    light_bumper: int = 0  # bits 0..5: L, FL, CL, CR, FR, R
    light_bump_signals: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0)
    wall: bool = False
    wall_signal: int = 0
    stasis: int = 0  # bit0 toggling while moving forward


class Create2Body(Protocol):
    """The robot's body: takes wheel commands, reports its sensors."""

    def drive_pwm(self, right_pwm: int, left_pwm: int) -> None:
        """Motor PWM per wheel, -255..255 (already clamped by the caller)."""

    def drive_direct(self, right_mmps: int, left_mmps: int) -> None:
        """Wheel speed per wheel, -500..500 mm/s (already clamped by the caller)."""

    def physical(self) -> Create2Physical:
        """The hardware's readings now."""
