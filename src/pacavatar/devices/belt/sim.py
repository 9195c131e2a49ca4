"""A simulated belt: holds the pattern with the board's time-to-live semantics, no bytes."""

from __future__ import annotations

import numpy as np

from pacavatar.clock import Clock
from pacavatar.devices.belt.base import Belt
from pacavatar.msgs import N_BELT, BeltPattern

__all__ = ["SimBelt", "clip_pattern"]

TTL_MIN_MS = 1
TTL_MAX_MS = 65535


def clip_pattern(pattern: BeltPattern) -> BeltPattern:
    """The pattern a belt actually applies: intensities clipped to 0..255 (uint8), ttl to 1..65535 ms."""
    levels = np.asarray(pattern.intensities, dtype=np.int64).reshape(-1)
    levels = np.minimum(np.maximum(levels, 0), 255).astype(np.uint8)  # np.clip's result, without its overhead
    if levels.shape != (N_BELT,):
        raise ValueError(f"a belt pattern has {N_BELT} intensities, got {levels.shape[0]}")
    levels.flags.writeable = False
    ttl_ms = int(min(max(int(pattern.ttl_ms), TTL_MIN_MS), TTL_MAX_MS))
    return BeltPattern(t_s=pattern.t_s, intensities=levels, ttl_ms=ttl_ms)


class SimBelt(Belt):
    """8 motors that follow ``send()`` and all stop ``ttl_ms`` after the last pattern (boards.md)."""

    def __init__(self, clock: Clock) -> None:
        super().__init__()
        self.clock = clock
        self._levels = np.zeros(N_BELT, dtype=np.uint8)
        self._until_s = -np.inf
        self._connected = False
        self._sent = 0

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._levels = np.zeros(N_BELT, dtype=np.uint8)
        self._until_s = -np.inf
        self._connected = False

    def send(self, pattern: BeltPattern) -> BeltPattern:
        sent = clip_pattern(pattern)
        if self._connected:
            self._levels = np.array(sent.intensities, dtype=np.uint8)
            self._until_s = self.clock.now() + sent.ttl_ms / 1000.0
            self._sent += 1
        return sent

    def intensities(self, t_s: float) -> np.ndarray:
        """The 8 motor intensities (uint8) at ``t_s``: all 0 once the time-to-live has run out."""
        if t_s >= self._until_s:
            return np.zeros(N_BELT, dtype=np.uint8)
        return self._levels.copy()

    def stats(self) -> dict[str, float]:
        return {"sent": self._sent, "acks_missing": 0, "errors": 0, "reconnects": 0}
