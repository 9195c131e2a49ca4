"""A conformance check for gaze sources (as Gymnasium's ``check_env``), run on every source.

``check_gaze(src, advance)`` connects ``src``, lets time pass with ``advance(dt_s)`` (advance a
``SimClock``, push samples, or wait for a server), and checks what the ``GazeSource`` interface
promises: lists of ``GazeSample``, oldest first and never repeating, finite normalised positions
for valid samples, counters that only grow, events as ``Event``, a ``disconnect`` that can be
called twice. It raises ``ConformanceError`` naming the broken promise, and returns a summary.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pacavatar.devices._conformance import ConformanceError, check_events, check_stats
from pacavatar.devices._conformance import require as _require
from pacavatar.devices.gaze.base import GazeSource
from pacavatar.msgs import GazeSample

__all__ = ["ConformanceError", "check_gaze"]


def check_gaze(
    src: GazeSource,
    advance: Callable[[float], None],
    duration_s: float = 1.0,
    step_s: float = 0.05,
    min_samples: int = 1,
) -> dict[str, int]:
    """Check ``src`` for ``duration_s`` of (simulated or real) time in steps of ``step_s``.

    Returns ``{"samples": n, "valid": n_valid, "reads": n_reads, "events": n_events}``.
    """
    _require(isinstance(src, GazeSource), f"{type(src).__name__} is not a GazeSource")
    src.connect()
    try:
        last_t = -math.inf
        n = n_valid = reads = n_events = 0
        stats = check_stats({}, src.stats())
        t_spent = 0.0
        while t_spent < duration_s - 1e-12:
            advance(step_s)
            t_spent += step_s
            batch = src.read()
            reads += 1
            _require(isinstance(batch, list), f"read() returned {type(batch).__name__}, not a list")
            for s in batch:
                _require(isinstance(s, GazeSample), f"read() gave a {type(s).__name__}")
                _require(math.isfinite(s.t_s), f"sample time {s.t_s!r} is not finite")
                _require(s.t_s >= last_t, f"samples out of order or repeated ({s.t_s} after {last_t})")
                last_t = s.t_s
                if s.valid:
                    _require(
                        math.isfinite(s.x) and math.isfinite(s.y),
                        f"valid sample with a non-finite position ({s.x}, {s.y})",
                    )
                    _require(
                        -1.0 <= s.x <= 2.0 and -1.0 <= s.y <= 2.0,
                        f"valid sample ({s.x}, {s.y}) is not normalised to the display",
                    )
                    n_valid += 1
                n += 1
            n_events += check_events(src.events())
            stats = check_stats(stats, src.stats())
        _require(n >= min_samples, f"only {n} samples in {duration_s} s (wanted at least {min_samples})")
        _require(n_valid > 0, "no valid sample at all")
    finally:
        src.disconnect()
    src.disconnect()  # idempotent
    after = src.read()
    _require(isinstance(after, list), "read() after disconnect() must still return a list")
    return {"samples": n, "valid": n_valid, "reads": reads, "events": n_events}
