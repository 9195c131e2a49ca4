"""SimPressureMat: frames straight from the source at the set rate on the given clock."""

from __future__ import annotations

import numpy as np
import pytest

from _fakes import RampSource, ramp_counts
from pacavatar.clock import SimClock
from pacavatar.devices.pressure_mat.sim import SimPressureMat


def test_frames_at_rate_with_source_counts():
    clock = SimClock(2.0)
    mat = SimPressureMat(RampSource(), clock, rate_hz=50)
    mat.connect()
    clock.advance(0.1)
    frames = mat.read()
    assert [f.t_s for f in frames] == pytest.approx([2.02, 2.04, 2.06, 2.08, 2.10])
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(frames[2].counts, ramp_counts(2.06))
    assert frames[0].counts.dtype == np.uint16 and not frames[0].counts.flags.writeable
    assert mat.read() == []
    assert mat.stats()["frames_ok"] == 5


@pytest.mark.parametrize("rate", [9, 201])
def test_rate_validated(rate):
    with pytest.raises(ValueError, match="10..200"):
        SimPressureMat(RampSource(), SimClock(), rate_hz=rate)


def test_not_connected_reads_nothing():
    clock = SimClock()
    mat = SimPressureMat(RampSource(), clock)
    clock.advance(1.0)
    assert mat.read() == []
    mat.connect()
    mat.disconnect()
    clock.advance(1.0)
    assert mat.read() == []
