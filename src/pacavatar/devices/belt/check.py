"""A public conformance check for any :class:`Belt`, in the manner of Gymnasium's check_env.

    from pacavatar.devices.belt.check import check_belt
    report = check_belt(belt, advance=clock.advance, motors=lambda: emu.intensities(clock.now()))

``advance(dt_s)`` lets ``dt_s`` seconds pass (advance a ``SimClock``, or ``time.sleep`` live).
``motors`` (optional) returns what the 8 motors do now; with it the check also verifies that the
motors follow the patterns, stay on while patterns are re-sent inside their time-to-live, stop by
themselves when it runs out (boards.md), and are off after ``disconnect()``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from pacavatar.devices._conformance import ConformanceError, check_events, check_stats
from pacavatar.devices._conformance import require as _require
from pacavatar.devices.belt.base import Belt
from pacavatar.msgs import N_BELT, BeltPattern

__all__ = ["ConformanceError", "check_belt"]

SEND_MAX_S = 0.05
"""send() must not wait for the board: each call returns within this wall time."""


def _check_sent(sent, want: np.ndarray, ttl_ms: int) -> None:
    _require(isinstance(sent, BeltPattern), f"send() must return the BeltPattern sent, got {type(sent).__name__}")
    lv = sent.intensities
    _require(isinstance(lv, np.ndarray) and lv.shape == (N_BELT,), "sent intensities must be a (8,) array")
    _require(lv.dtype == np.uint8, f"sent intensities must be uint8, got {lv.dtype}")
    _require(
        np.array_equal(lv, want), f"send() must clip intensities to 0..255: sent {lv.tolist()}, want {want.tolist()}"
    )
    _require(sent.ttl_ms == ttl_ms, f"send() must clip ttl_ms to 1..65535: sent {sent.ttl_ms}, want {ttl_ms}")


def _timed_send(belt: Belt, pattern: BeltPattern) -> BeltPattern:
    t0 = time.perf_counter()
    sent = belt.send(pattern)
    dt = time.perf_counter() - t0
    _require(dt <= SEND_MAX_S, f"send() took {dt * 1000:.0f} ms: it must not wait for the board's ACK")
    return sent


def check_belt(
    belt: Belt,
    advance: Callable[[float], None],
    motors: Callable[[], np.ndarray] | None = None,
) -> dict:
    """Check ``belt`` against the Belt contract; returns a small report, raises
    :class:`ConformanceError` on the first broken rule."""
    _require(isinstance(belt, Belt), f"{type(belt).__name__} is not a Belt")
    belt.connect()
    try:
        stats0 = belt.stats()
        # clipping: intensities to 0..255, ttl to 1..65535 ms
        raw = np.array([-10, 0, 1, 127, 128, 254, 255, 400])
        _check_sent(_timed_send(belt, BeltPattern(0.0, raw, ttl_ms=0)), np.clip(raw, 0, 255).astype(np.uint8), 1)
        _check_sent(
            _timed_send(belt, BeltPattern(0.0, raw, ttl_ms=100_000)), np.clip(raw, 0, 255).astype(np.uint8), 65535
        )
        try:
            belt.send(BeltPattern(0.0, np.zeros(7, dtype=np.uint8)))
        except ValueError:
            pass
        else:
            raise ConformanceError("send() must refuse a pattern that does not have 8 intensities (ValueError)")
        # the motors follow, stay on while re-sent inside the ttl, and stop when it runs out
        levels = np.array([10, 20, 30, 40, 50, 60, 70, 80], dtype=np.uint8)
        ttl_ms = 200
        for _ in range(5):
            sent = _timed_send(belt, BeltPattern(0.0, levels, ttl_ms=ttl_ms))
            _check_sent(sent, levels, ttl_ms)
            advance(0.1)
            if motors is not None:
                now = np.asarray(motors())
                _require(
                    np.array_equal(now, levels),
                    f"motors {now.tolist()} do not follow the pattern re-sent inside its ttl",
                )
        advance(0.15)
        if motors is not None:
            now = np.asarray(motors())
            _require(not now.any(), f"motors still on {now.tolist()} after the ttl ran out")
        check_events(belt.events())
        check_stats(stats0, belt.stats())
        # leave something on, so that disconnect has to switch it off
        belt.send(BeltPattern(0.0, levels, ttl_ms=5000))
        advance(0.02)
    finally:
        belt.disconnect()
    advance(0.02)
    if motors is not None:
        now = np.asarray(motors())
        _require(not now.any(), f"motors still on {now.tolist()} after disconnect()")
    belt.disconnect()  # idempotent
    after = belt.send(BeltPattern(0.0, levels, ttl_ms=100))  # must not raise when not connected
    _require(isinstance(after, BeltPattern), "send() after disconnect() must still return a BeltPattern")
    if motors is not None:
        advance(0.02)
        now = np.asarray(motors())
        _require(not now.any(), "send() after disconnect() must not drive the motors")
    belt.connect()  # the belt comes back
    try:
        _timed_send(belt, BeltPattern(0.0, levels, ttl_ms=100))
        advance(0.02)
        if motors is not None:
            _require(np.array_equal(np.asarray(motors()), levels), "motors do not follow after connecting again")
    finally:
        belt.disconnect()
    return {"stats": belt.stats()}
