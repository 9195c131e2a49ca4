"""What every device kind's conformance checker (``devices/*/check.py``) shares: the one error class,
the rule helper, and the checks of the counters and events every ``Device`` has.

Each checker raises :class:`ConformanceError` (an ``AssertionError``) on the first broken rule; its
message says which rule.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import NoReturn

from pacavatar.msgs import Event

__all__ = ["ConformanceError", "check_events", "check_stats", "fail", "require"]


class ConformanceError(AssertionError):
    """A device broke its interface's contract; the message says which rule."""


def fail(rule: str) -> NoReturn:
    raise ConformanceError(rule)


def require(ok: object, rule: str) -> None:
    """:class:`ConformanceError` with ``rule`` unless ``ok``."""
    if not ok:
        raise ConformanceError(rule)


def check_stats(before: object, after: object, gauges: Collection[str] = ()) -> dict:
    """``stats()`` is a dict of str -> int whose counters keep their keys and never go down (the
    ``gauges`` are readings that may); returns ``after``. ``before`` may be ``{}`` (the first look)."""
    for d in (before, after):
        require(isinstance(d, dict), f"stats() must return a dict, got {type(d).__name__}")
        assert isinstance(d, dict)
        for k, v in d.items():
            number = (int, float) if k in gauges else int
            require(
                isinstance(k, str) and isinstance(v, number) and not isinstance(v, bool),
                f"stats() must map str to int: {k!r}: {v!r} is not str -> int",
            )
    assert isinstance(before, dict) and isinstance(after, dict)
    for k, v in before.items():
        if k in gauges:
            continue
        require(k in after, f"stats() lost the counter {k!r}")
        require(after[k] >= v, f"stats()[{k!r}] went down from {v} to {after[k]}: counters only grow")
    return after


def check_events(events: object) -> int:
    """What ``events()`` returned is a list of ``Event``; returns how many there were."""
    require(isinstance(events, list), f"events() must return a list, got {type(events).__name__}")
    assert isinstance(events, list)
    for e in events:
        require(isinstance(e, Event), f"events() must return Events, got a {type(e).__name__}")
    return len(events)
