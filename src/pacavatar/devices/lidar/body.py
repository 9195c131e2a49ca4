"""What a simulated lidar measures: the world answers range queries."""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["LidarBody"]


class LidarBody(Protocol):
    def measure(self, t_s: float, angles_rad: np.ndarray) -> np.ndarray:
        """Ranges in metres for bearings ``angles_rad`` (counter-clockwise from the scanner's
        forward axis) from the scanner's pose at ``t_s``. ``nan`` = invalid / no return."""
