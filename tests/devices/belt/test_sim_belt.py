"""SimBelt: same clipping and time-to-live as the VIB8 board, no bytes."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.belt.sim import SimBelt, clip_pattern
from pacavatar.msgs import BeltPattern


def test_clip_pattern():
    p = clip_pattern(BeltPattern(1.5, np.array([-1, 0, 5, 255, 256, 1000, 3, 4]), ttl_ms=0))
    assert p.intensities.tolist() == [0, 0, 5, 255, 255, 255, 3, 4]
    assert p.intensities.dtype == np.uint8 and p.ttl_ms == 1 and p.t_s == 1.5
    assert clip_pattern(BeltPattern(0.0, np.zeros(8), ttl_ms=70000)).ttl_ms == 65535
    with pytest.raises(ValueError, match="8 intensities"):
        clip_pattern(BeltPattern(0.0, np.zeros(9)))


def test_ttl_stop_and_disconnect():
    clock = SimClock()
    belt = SimBelt(clock)
    belt.connect()
    belt.send(BeltPattern(0.0, np.full(8, 40), ttl_ms=300))
    clock.advance(0.299)
    assert belt.intensities(clock.now()).tolist() == [40] * 8
    clock.advance(0.001)
    assert not belt.intensities(clock.now()).any()
    belt.send(BeltPattern(0.0, np.full(8, 40), ttl_ms=300))
    belt.disconnect()
    assert not belt.intensities(clock.now()).any()
    belt.send(BeltPattern(0.0, np.full(8, 40), ttl_ms=300))
    assert not belt.intensities(clock.now()).any()
    assert belt.stats()["sent"] == 2
