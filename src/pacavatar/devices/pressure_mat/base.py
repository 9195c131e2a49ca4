"""The pressure-mattress interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import PressureFrame

__all__ = ["PressureMat"]


class PressureMat(Device):
    """16 force-sensing resistors. ``read()`` returns the frames received since the last call,
    oldest first (raw 12-bit counts, layout of ``boards.md``)."""

    name = "mat"

    @abstractmethod
    def read(self) -> list[PressureFrame]: ...
