"""The mobile-base interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import BaseState, WheelCommand

__all__ = ["MobileBase"]


class MobileBase(Device):
    """A differential-drive base driven by wheel PWM (Create 2 Drive PWM, right wheel first).

    * ``read()`` returns the sensor states received since the last call, oldest first.
    * ``drive_pwm(cmd)`` sends a command and returns the command *actually* sent, after clamping
      to -255..255 (LeRobot's ``send_action`` rule).
    * ``stop()`` sends zero PWM at once.
    * ``disconnect()`` leaves the base stopped (and, on a Create 2, in Passive so it charges).
    Safety-driven bumps, cliffs, wheel drops and mode falls appear in ``events()``.
    """

    name = "base"

    @abstractmethod
    def read(self) -> list[BaseState]: ...

    @abstractmethod
    def drive_pwm(self, cmd: WheelCommand) -> WheelCommand: ...

    @abstractmethod
    def stop(self) -> None: ...
