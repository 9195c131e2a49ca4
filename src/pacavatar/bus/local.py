"""The in-process bus: synchronous publish/subscribe for one machine and for tests.

``publish`` delivers to every subscriber of the topic before it returns, in subscription order
(the ``subscribe_all`` handlers first), so a lockstep session stays deterministic. A subscriber
that raises is logged and counted; the publisher and the other subscribers go on (a bad consumer
must not stop the robot).

Hot: a simulated session publishes about 700 messages per simulated second. Each topic's handlers
are kept as one tuple (``_routes``), rebuilt when a subscription changes, so ``publish`` is one
dictionary look-up and a loop. A subscription made while a message is being delivered takes effect
from the next ``publish``.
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
        self._routes: dict[str, tuple[Handler, ...]] = {}  # topic -> every handler of it, in delivery order
        self.published = 0
        self.handler_errors = 0

    def subscribe(self, topic: str, handler: Handler) -> None:
        self._subs[topic].append(handler)
        self._routes.clear()

    def unsubscribe(self, topic: str, handler: Handler) -> None:
        """Stop delivering ``topic`` to ``handler`` (one subscription of it, if any; equal bound
        methods are the same handler)."""
        subs = self._subs.get(topic)
        if subs is not None and handler in subs:
            subs.remove(handler)
            self._routes.clear()

    def subscribe_all(self, handler: Handler) -> None:
        self._all.append(handler)
        self._routes.clear()

    def _route(self, topic: str) -> tuple[Handler, ...]:
        route = self._routes[topic] = (*self._all, *self._subs.get(topic, ()))
        return route

    def publish(self, topic: str, msg: Any) -> None:
        self.published += 1
        route = self._routes.get(topic)
        if route is None:
            route = self._route(topic)
        for h in route:
            try:
                h(topic, msg)
            except Exception:
                self.handler_errors += 1
                log.exception("bus subscriber %r failed on %s", h, topic)
