"""The in-process bus: synchronous publish/subscribe for one machine and for tests.

``publish`` delivers to every subscriber of the topic before it returns, in subscription order,
so a lockstep session stays deterministic. A subscriber that raises is logged and counted; the
publisher and the other subscribers go on (a bad consumer must not stop the robot).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Callable
from typing import Any

__all__ = ["LocalBus"]

log = logging.getLogger(__name__)

Handler = Callable[[str, Any], None]


class LocalBus:
    def __init__(self) -> None:
        self._subs: dict[str, list[Handler]] = defaultdict(list)
        self._all: list[Handler] = []
        self.published = 0
        self.handler_errors = 0

    def subscribe(self, topic: str, handler: Handler) -> None:
        self._subs[topic].append(handler)

    def unsubscribe(self, topic: str, handler: Handler) -> None:
        """Stop delivering ``topic`` to ``handler`` (one subscription of it, if any; equal bound
        methods are the same handler)."""
        subs = self._subs.get(topic)
        if subs is not None and handler in subs:
            subs.remove(handler)

    def subscribe_all(self, handler: Handler) -> None:
        self._all.append(handler)

    def publish(self, topic: str, msg: Any) -> None:
        self.published += 1
        for h in self._all:
            self._call(h, topic, msg)
        for h in self._subs.get(topic, ()):
            self._call(h, topic, msg)

    def _call(self, h: Handler, topic: str, msg: Any) -> None:
        try:
            h(topic, msg)
        except Exception:
            self.handler_errors += 1
            log.exception("bus subscriber %r failed on %s", h, topic)
