"""Clocks. Components never call ``time.time()``: they are given a clock.

``SimClock`` is advanced by the lockstep runner; ``WallClock`` reads the monotonic wall clock for
live runs. Both return seconds as float from ``now()``.
"""

from __future__ import annotations

import time
from typing import Protocol

__all__ = ["Clock", "SimClock", "WallClock"]


class Clock(Protocol):
    def now(self) -> float: ...


class SimClock:
    """A clock that only moves when told to (integer microseconds inside, so no float drift)."""

    __slots__ = ("_t_us",)

    def __init__(self, t0_s: float = 0.0) -> None:
        self._t_us = int(round(t0_s * 1e6))

    def now(self) -> float:
        return self._t_us * 1e-6

    @property
    def now_us(self) -> int:
        return self._t_us

    def set_us(self, t_us: int) -> None:
        if t_us < self._t_us:
            raise ValueError(f"SimClock cannot go backwards ({t_us} us < {self._t_us} us)")
        self._t_us = t_us

    def advance(self, dt_s: float) -> None:
        self.set_us(self._t_us + int(round(dt_s * 1e6)))


class WallClock:
    """Monotonic wall time in seconds since this clock was made."""

    __slots__ = ("_t0",)

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0
