"""The simulated lidar: ``LaserScan`` straight from a ``LidarBody``, no bytes.

Same angle grid and conventions as the G4 driver (``g4_codec.scan_grid`` /
``classify_ranges``): ``angle_bins`` counter-clockwise bins from -pi, ranges in metres, ``nan``
where the body reports no valid return, ``+inf`` beyond ``range_max_m``, ``-inf`` below
``range_min_m``. Revolution ``r`` covers ``[t0 + r T, t0 + (r + 1) T)`` with ``T = 1 /
scan_frequency_hz`` and ``t0`` the clock at ``connect()``; ``read()`` returns the revolutions that
ended by the clock's now, measured at the middle of each revolution.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacavatar.clock import Clock
from pacavatar.devices.lidar.base import Lidar
from pacavatar.devices.lidar.body import LidarBody
from pacavatar.devices.lidar.g4_codec import classify_ranges, scan_grid
from pacavatar.msgs import LaserScan

__all__ = ["SimLidar", "SimLidarConfig"]


@dataclass(frozen=True, slots=True)
class SimLidarConfig:
    """Scan rate (Hz), angle bins and range limits (m); defaults match ``G4Config``."""

    scan_frequency_hz: float = 7.0
    angle_bins: int = 720
    range_min_m: float = 0.28
    range_max_m: float = 16.0

    def __post_init__(self) -> None:
        if not self.scan_frequency_hz > 0:
            raise ValueError(f"scan_frequency_hz must be > 0, got {self.scan_frequency_hz}")
        if self.angle_bins < 4:
            raise ValueError(f"angle_bins must be >= 4, got {self.angle_bins}")
        if not 0.0 <= self.range_min_m < self.range_max_m:
            raise ValueError("need 0 <= range_min_m < range_max_m")


class SimLidar(Lidar):
    """A lidar that samples ``body`` at the scan rate of ``config`` on ``clock``.

    ``clock`` is a callable returning seconds (``SimClock().now``) or an object with ``now()``.
    """

    def __init__(
        self,
        body: LidarBody,
        clock: Callable[[], float] | Clock,
        config: SimLidarConfig = SimLidarConfig(),
    ) -> None:
        super().__init__()
        self.body = body
        self.config = config
        self._now: Callable[[], float] = clock if callable(clock) else clock.now
        self._angle_min, self._angle_inc = scan_grid(config.angle_bins)
        self._angles = self._angle_min + self._angle_inc * np.arange(config.angle_bins)
        self._connected = False
        self._t0 = 0.0
        self._next_rev = 0
        self._scans = 0

    def connect(self) -> None:
        if self._connected:
            return
        self._connected = True
        self._t0 = self._now()
        self._next_rev = 0

    def disconnect(self) -> None:
        self._connected = False

    def read(self) -> list[LaserScan]:
        if not self._connected:
            return []
        cfg = self.config
        period = 1.0 / cfg.scan_frequency_hz
        done = math.floor((self._now() - self._t0) * cfg.scan_frequency_hz + 1e-9)
        out = []
        for r in range(self._next_rev, done):
            t_start = self._t0 + r * period
            ranges = np.asarray(self.body.measure(t_start + 0.5 * period, self._angles), np.float64)
            out.append(
                LaserScan(
                    t_s=t_start,
                    angle_min_rad=self._angle_min,
                    angle_increment_rad=self._angle_inc,
                    ranges_m=classify_ranges(ranges, cfg.range_min_m, cfg.range_max_m).astype(np.float32),
                    range_min_m=cfg.range_min_m,
                    range_max_m=cfg.range_max_m,
                    scan_time_s=period,
                    time_increment_s=0.0,
                )
            )
        self._next_rev = max(self._next_rev, done)
        self._scans += len(out)
        return out

    def stats(self) -> dict:
        return {
            "scans": self._scans,
            "revolutions_per_s": self.config.scan_frequency_hz,
            "points_per_scan": self.config.angle_bins,
        }
