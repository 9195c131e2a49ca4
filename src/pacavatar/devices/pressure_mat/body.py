"""What a simulated mattress senses: the operator's body pressing on it."""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["PressureSource"]


class PressureSource(Protocol):
    def counts(self, t_s: float) -> np.ndarray:
        """The 16 raw ADC counts (uint16, 0..4095) the FSRs read at ``t_s`` (boards.md layout)."""
