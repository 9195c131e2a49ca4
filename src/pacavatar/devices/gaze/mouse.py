"""The mouse as a gaze source: the display feeds pointer positions, the session reads them.

Used when no eye tracker is attached (demos, testing the display): ``push(x_norm, y_norm)`` from
the display's mouse handler (any thread), ``read()`` drains the samples oldest first.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

from pacavatar.clock import Clock, WallClock
from pacavatar.devices._locking import ThreadSafeEvents
from pacavatar.devices.gaze.base import GazeSource
from pacavatar.msgs import GazeSample

__all__ = ["MouseGaze", "MouseGazeConfig"]


@dataclass(frozen=True, slots=True)
class MouseGazeConfig:
    max_queue: int = 1024  # samples kept between reads; the oldest are dropped (and counted)


class MouseGaze(ThreadSafeEvents, GazeSource):
    """A gaze source fed by ``push``. Samples pushed while disconnected are ignored."""

    name = "gaze.mouse"

    def __init__(self, clock: Clock | None = None, config: MouseGazeConfig | None = None) -> None:
        super().__init__()
        self._init_event_lock()
        self.config = config or MouseGazeConfig()
        self._clock = clock or WallClock()
        self._lock = threading.Lock()
        self._queue: deque[GazeSample] = deque()
        self._connected = False
        self._last_t_s = -math.inf
        self._stats = {"pushed": 0, "dropped": 0, "rejected": 0}

    def connect(self) -> None:
        with self._lock:
            self._connected = True

    def disconnect(self) -> None:
        with self._lock:
            self._connected = False
            self._queue.clear()

    def push(self, x_norm: float, y_norm: float, t_s: float | None = None) -> bool:
        """Add a pointer position (normalised to the display). ``t_s`` defaults to now on the
        session clock. Returns False when the sample was not taken (disconnected, not finite)."""
        t = self._clock.now() if t_s is None else float(t_s)
        x, y = float(x_norm), float(y_norm)
        with self._lock:
            if not self._connected:
                return False
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(t)):
                self._stats["rejected"] += 1
                return False
            t = max(t, self._last_t_s)  # keep the stream in time order across reads
            self._last_t_s = t
            if len(self._queue) >= self.config.max_queue:
                self._queue.popleft()
                self._stats["dropped"] += 1
            self._queue.append(GazeSample(t, x, y, True))
            self._stats["pushed"] += 1
        return True

    def read(self) -> list[GazeSample]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def stats(self) -> dict[str, int]:
        with self._lock:
            return dict(self._stats)
