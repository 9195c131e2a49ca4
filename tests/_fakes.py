"""Fakes shared by the tests: one way to build each stand-in (``from _fakes import ...``; ``tests/``
is on the path by ``pythonpath`` in pyproject.toml's pytest section).

- ``base_state``: a mobile base report (``msgs.BaseState``) of a Create 2 at rest in SAFE mode;
- ``RampSource`` / ``ramp_counts``: a mattress whose counts tell the time.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pacavatar.msgs import BaseMode, BaseState

__all__ = ["base_state", "RampSource", "ramp_counts"]


def base_state(t_s: float, **changes: Any) -> BaseState:
    """A Create 2 report at ``t_s``: SAFE mode, no bump, wheel drop or cliff, encoders at 0,
    15.2 V, -300 mA, battery half charged (1348 of 2696 mAh); ``changes`` replace fields."""
    fields: dict[str, Any] = dict(
        t_s=t_s,
        mode=int(BaseMode.SAFE),
        bump_left=False,
        bump_right=False,
        wheel_drop_left=False,
        wheel_drop_right=False,
        cliffs=(False, False, False, False),
        left_encoder=0,
        right_encoder=0,
        voltage_mv=15200,
        current_ma=-300,
        battery_charge_mah=1348,
        battery_capacity_mah=2696,
    )
    fields.update(changes)
    return BaseState(**fields)


class RampSource:
    """Counts that tell the time: channel k at t reads (k * 250 + round(t * 1000)) % 4096."""

    def counts(self, t_s: float) -> np.ndarray:
        return ((np.arange(16) * 250 + round(t_s * 1000)) % 4096).astype(np.uint16)


def ramp_counts(t_s: float) -> np.ndarray:
    """``RampSource().counts(t_s)``."""
    return RampSource().counts(t_s)
