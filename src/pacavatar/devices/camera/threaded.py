"""Another camera's frames made on a thread of their own: its ``read()`` never waits for a frame.

A simulated camera renders and JPEG-encodes inside ``read()`` (``sim.py``): 5-10 ms at 640x480,
which a wall-clock control loop that calls ``read()`` cannot afford (issue 13 item 4: the live
robot's mattress -> Drive PWM p99 was 20 ms with the camera on). ``ThreadedCamera`` calls the
inner camera's ``read()`` on its own thread, every ``poll_s``, and keeps only the newest frame;
its own ``read()`` hands that frame out once and returns at once (None when there is no new one),
like ``OpenCVCamera``'s capture thread. The simulated renderer and simplejpeg release the GIL, so
the frame is made on the other core while the loop runs. A frame nobody read before the next one
is counted in ``stats()["overwritten"]``; a ``read()`` of the inner camera that raises is counted
(``read_errors``), reported once as a ``camera.error`` event per run of failures, and retried.

The lockstep session has its own version on the simulated clock (``pipelined.py``: each frame
made on a worker while the session steps on, handed out one frame period after it was taken).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping

from pacavatar.devices.camera.base import Camera
from pacavatar.msgs import CameraFrame, Event

__all__ = ["ThreadedCamera"]

log = logging.getLogger(__name__)


class ThreadedCamera(Camera):
    """``ThreadedCamera(inner, clock, poll_s)``: ``inner``'s frames, made on a thread; ``poll_s``
    is how often that thread asks ``inner`` for a frame (a quarter of the frame period is a good
    value: ``inner`` returns None between frames, at no cost); ``clock`` stamps its events."""

    def __init__(self, inner: Camera, clock: Callable[[], float], poll_s: float = 1.0 / 60.0) -> None:
        super().__init__()
        if not poll_s > 0:
            raise ValueError("poll_s must be positive")
        self.inner = inner
        self._clock = clock
        self.name = inner.name
        self.poll_s = float(poll_s)
        self._lock = threading.Lock()
        self._newest: CameraFrame | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failing = False
        self._stats = {"frames_made": 0, "read": 0, "overwritten": 0, "read_errors": 0}

    def connect(self) -> None:
        if self._thread is not None:
            return
        self.inner.connect()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-frames", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.inner.disconnect()
        with self._lock:
            self._newest = None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.inner.read()
            except Exception as exc:  # noqa: BLE001 - a failed frame is counted and retried; the thread goes on
                with self._lock:
                    self._stats["read_errors"] += 1
                if not self._failing:
                    self._failing = True
                    log.warning("camera %s: read failed: %s", self.name, exc)
                    self._emit(self._clock(), "camera.error", f"{type(exc).__name__}: {exc}")
                frame = None
            else:
                self._failing = False
            if frame is not None:
                with self._lock:
                    if self._newest is not None:
                        self._stats["overwritten"] += 1
                    self._newest = frame
                    self._stats["frames_made"] += 1
            self._stop.wait(self.poll_s)

    def read(self) -> CameraFrame | None:
        with self._lock:
            frame, self._newest = self._newest, None
            if frame is not None:
                self._stats["read"] += 1
        return frame

    def events(self) -> list[Event]:
        return self.inner.events() + super().events()

    def stats(self) -> Mapping[str, float]:
        with self._lock:
            own = dict(self._stats)
        return {**self.inner.stats(), **own}
