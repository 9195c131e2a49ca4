"""check_gaze must catch sources that break the GazeSource promises."""

from __future__ import annotations

import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.gaze.base import GazeSource
from pacavatar.devices.gaze.check import ConformanceError, check_gaze
from pacavatar.msgs import GazeSample


class Scripted(GazeSource):
    """A source whose reads and stats follow a script (one entry per read)."""

    def __init__(self, reads, stats=None):
        super().__init__()
        self._reads = list(reads)
        self._stats = list(stats or [])
        self.disconnects = 0

    def connect(self):
        pass

    def disconnect(self):
        self.disconnects += 1

    def read(self):
        return self._reads.pop(0) if self._reads else []

    def stats(self):
        return self._stats.pop(0) if self._stats else {}


def s(t, x=0.5, y=0.5, valid=True):
    return GazeSample(t, x, y, valid)


def run(src, n=4):
    return check_gaze(src, lambda dt: None, duration_s=n * 0.05)


def test_a_good_source_passes_and_is_disconnected():
    src = Scripted([[s(0.0)], [s(0.1), s(0.2)], [], [s(0.3, valid=False, x=float("nan"))]])
    assert run(src) == {"samples": 4, "valid": 3, "reads": 4, "events": 0}
    assert src.disconnects == 2


@pytest.mark.parametrize(
    "reads,stats,msg",
    [
        ([[s(0.2)], [s(0.1)]], None, "out of order"),
        ([[s(0.0, x=float("nan"))]], None, "non-finite position"),
        ([[s(0.0, x=5.0)]], None, "not normalised"),
        ([[(0.0, 0.5, 0.5)]], None, "gave a tuple"),
        ([[s(0.0)]], [{"samples": 3}, {"samples": 2}], "went down"),
        ([[s(0.0)]], [{"samples": 1.5}], "not str -> int"),
        ([[s(0.0, valid=False, x=float("nan"))]], None, "no valid sample"),
        ([], None, "only 0 samples"),
    ],
)
def test_broken_sources_are_caught(reads, stats, msg):
    src = Scripted(reads, stats)
    with pytest.raises(ConformanceError, match=msg):
        run(src)
    assert src.disconnects >= 1  # the check still disconnects what it connected


def test_a_source_that_returns_a_tuple_is_caught():
    class TupleSource(Scripted):
        def read(self):
            return (s(0.0),)

    with pytest.raises(ConformanceError, match="not a list"):
        run(TupleSource([]))


def test_not_a_gaze_source():
    with pytest.raises(ConformanceError, match="not a GazeSource"):
        check_gaze(object(), lambda dt: None)  # type: ignore[arg-type]


def test_sim_clock_advance_is_what_moves_time():
    from pacavatar.devices.gaze.sim import SimGaze

    clock = SimClock()
    with pytest.raises(ConformanceError, match="only 1 samples"):
        check_gaze(SimGaze(lambda t: (0.5, 0.5), clock), lambda dt: None, min_samples=2)
