"""The belt interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import BeltPattern

__all__ = ["Belt", "NullBelt"]


class Belt(Device):
    """8 vibration motors. ``send(p)`` sets the pattern and returns what was actually sent
    (intensities clipped to 0..255). The caller re-sends inside ``ttl_ms``."""

    name = "belt"

    @abstractmethod
    def send(self, pattern: BeltPattern) -> BeltPattern: ...


class NullBelt(Belt):
    """No belt attached: accepts patterns and does nothing (a null object, not an ``if``)."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: int = 0

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def send(self, pattern: BeltPattern) -> BeltPattern:
        self.sent += 1
        return pattern
