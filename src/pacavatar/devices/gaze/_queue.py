"""The bounded, thread-safe sample queue behind the gaze sources fed from other threads."""

from __future__ import annotations

import math
import threading
from collections import deque

from pacavatar.msgs import GazeSample

__all__ = ["SampleQueue"]


class SampleQueue:
    """``put`` from any thread, ``drain`` from the reader. Holds at most ``max_len`` samples (the
    oldest go first, counted in ``dropped``); times never go backwards (a late stamp is raised to
    the newest one so far)."""

    def __init__(self, max_len: int) -> None:
        if max_len < 1:
            raise ValueError("max_len must be at least 1")
        self._lock = threading.Lock()
        self._q: deque[GazeSample] = deque()
        self._max_len = max_len
        self._last_t_s = -math.inf
        self.put_count = 0
        self.dropped = 0

    def put(self, t_s: float, x: float, y: float, valid: bool = True) -> None:
        with self._lock:
            t_s = max(t_s, self._last_t_s)
            self._last_t_s = t_s
            if len(self._q) >= self._max_len:
                self._q.popleft()
                self.dropped += 1
            self._q.append(GazeSample(t_s, x, y, valid))
            self.put_count += 1

    def drain(self) -> list[GazeSample]:
        with self._lock:
            out = list(self._q)
            self._q.clear()
        return out

    def clear(self) -> None:
        with self._lock:
            self._q.clear()
