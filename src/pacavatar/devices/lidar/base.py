"""The lidar interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import LaserScan

__all__ = ["Lidar"]


class Lidar(Device):
    """A spinning 2-D laser scanner. ``read()`` returns the revolutions completed since the last
    call, oldest first, as ``LaserScan`` (angles counter-clockwise, ranges in metres, REP 117)."""

    name = "lidar"

    @abstractmethod
    def read(self) -> list[LaserScan]: ...
