"""The camera interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import CameraFrame

__all__ = ["Camera"]


class Camera(Device):
    """``read()`` returns the newest frame since the last call, or None (JPEG in ``jpeg``)."""

    name = "camera"

    @abstractmethod
    def read(self) -> CameraFrame | None: ...
