"""Thread-safe events for devices that run a reader thread (camera capture, gaze streams).

``Device._emit``/``Device.events`` swap a plain list, which can lose an event emitted by a reader
thread between the read and the swap. Devices with their own threads mix this in first.
"""

from __future__ import annotations

import threading

from pacavatar.msgs import Event

__all__ = ["ThreadSafeEvents"]


class ThreadSafeEvents:
    """Mixin (before ``Device`` in the bases): ``_emit`` and ``events`` under one lock."""

    _events: list[Event]
    name: str

    def _init_event_lock(self) -> None:
        self._events_lock = threading.Lock()

    def _emit(self, t_s: float, kind: str, detail: str = "", **data) -> None:
        ev = Event(t_s=t_s, kind=kind, detail=detail, source=self.name, data=data)
        with self._events_lock:
            self._events.append(ev)

    def events(self) -> list[Event]:
        with self._events_lock:
            ev, self._events = self._events, []
        return ev
