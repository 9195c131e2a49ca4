"""The mouse hook gaze source."""

from __future__ import annotations

import threading

from pacavatar.clock import SimClock
from pacavatar.devices.gaze.check import check_gaze
from pacavatar.devices.gaze.mouse import MouseGaze, MouseGazeConfig


def test_push_then_read_drains_in_order():
    clock = SimClock()
    m = MouseGaze(clock)
    m.connect()
    m.push(0.1, 0.2)
    clock.advance(0.01)
    m.push(0.3, 0.4)
    m.push(0.5, 0.6, t_s=5.0)
    got = m.read()
    assert [(s.x, s.y) for s in got] == [(0.1, 0.2), (0.3, 0.4), (0.5, 0.6)]
    assert [s.t_s for s in got] == [0.0, 0.01, 5.0]
    assert m.read() == []
    # an older timestamp is not allowed to go back in time
    m.push(0.7, 0.7, t_s=1.0)
    assert m.read()[0].t_s == 5.0


def test_rejects_non_finite_and_ignores_when_disconnected():
    m = MouseGaze(SimClock())
    assert m.push(0.5, 0.5) is False
    m.connect()
    assert m.push(float("nan"), 0.5) is False
    assert m.push(0.5, 0.5) is True
    assert m.stats() == {"pushed": 1, "dropped": 0, "rejected": 1}
    m.disconnect()
    assert m.read() == []


def test_queue_bound_drops_oldest_and_counts():
    m = MouseGaze(SimClock(), MouseGazeConfig(max_queue=3))
    m.connect()
    for i in range(5):
        m.push(i / 10, 0.0)
    got = m.read()
    assert [s.x for s in got] == [0.2, 0.3, 0.4]
    assert m.stats()["dropped"] == 2


def test_thread_safe_pushes():
    m = MouseGaze(SimClock(), MouseGazeConfig(max_queue=100_000))
    m.connect()
    got = []

    def pusher(k):
        for i in range(2000):
            m.push(k / 10, i / 2000)

    threads = [threading.Thread(target=pusher, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    while any(th.is_alive() for th in threads):
        got += m.read()
    for th in threads:
        th.join()
    got += m.read()
    assert len(got) == 8000
    for k in range(4):
        ys = [s.y for s in got if s.x == k / 10]
        assert ys == sorted(ys) and len(ys) == 2000


def test_conformance():
    clock = SimClock()
    m = MouseGaze(clock)

    def advance(dt):
        clock.advance(dt)
        m.push(0.4, 0.6)

    assert check_gaze(m, advance, duration_s=0.5)["samples"] == 10
