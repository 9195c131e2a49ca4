"""The gaze-source interface."""

from __future__ import annotations

from abc import abstractmethod

from pacavatar.devices.base import Device
from pacavatar.msgs import GazeSample

__all__ = ["GazeSource"]


class GazeSource(Device):
    """``read()`` returns the gaze samples received since the last call, oldest first,
    normalised to the display ((0,0) top-left, (1,1) bottom-right; may fall outside)."""

    name = "gaze"

    @abstractmethod
    def read(self) -> list[GazeSample]: ...
