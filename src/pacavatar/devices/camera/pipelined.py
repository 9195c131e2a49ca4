"""A simulated camera whose frames are made on a thread of their own, one frame period late.

In the lockstep session (``nodes/session.py``) the camera was the largest item of the loop: each
frame rendered and JPEG-encoded inside ``read()`` while everything else waited. ``PipelinedCamera``
splits ``SimCamera.read()`` in two: at each frame slot it takes the frame that is due (its time,
number, the robot's pose and the noise seed: ``SimCamera.take``) and hands it to its worker thread,
which renders and encodes it (``SimCamera.finish``: the renderer's kernels and simplejpeg release
the GIL, so this runs on the other core while the session steps on); the frame it returns is the
previous slot's, finished meanwhile (it waits for it if need be). So every frame reaches its
readers one frame period (67 ms at 15 Hz) after its capture time ``t_s``, which it keeps, as a
webcam's frame reaches the display after it was exposed; what a frame shows and when it is handed
out depend only on the simulated clock, never on the threads' speed, so a seed gives the same
session. The frame still in the worker at ``disconnect()`` is never handed out
(``stats()["dropped_at_disconnect"]``).

The live robot has its own wall-clock version (``threaded.py``, the newest frame, no waiting).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Mapping

from pacavatar.devices.camera.base import Camera
from pacavatar.devices.camera.sim import PendingFrame, SimCamera
from pacavatar.msgs import CameraFrame, Event

__all__ = ["PipelinedCamera"]


class PipelinedCamera(Camera):
    """``PipelinedCamera(inner)``: ``inner``'s frames (a ``SimCamera`` built with ``prepare``),
    made on a worker thread and handed out at the next frame slot."""

    def __init__(self, inner: SimCamera) -> None:
        super().__init__()
        if not inner.prepares:
            raise ValueError("PipelinedCamera needs a SimCamera built with prepare= (the frame taken at its slot)")
        self.inner = inner
        self.name = inner.name
        self._jobs: queue.SimpleQueue[PendingFrame | None] = queue.SimpleQueue()
        self._done: queue.SimpleQueue[CameraFrame | BaseException] = queue.SimpleQueue()
        self._in_flight = 0
        self._thread: threading.Thread | None = None
        self._stats = {"dropped_at_disconnect": 0}

    def connect(self) -> None:
        self.inner.connect()
        if self._thread is None:
            # a daemon thread: the report's figure worker forks only when every other thread is one
            self._thread = threading.Thread(target=self._run, name=f"{self.name}-pipeline", daemon=True)
            self._thread.start()

    def disconnect(self) -> None:
        while self._in_flight:  # the worker finishes what it holds, which is then dropped
            self._done.get()
            self._in_flight -= 1
            self._stats["dropped_at_disconnect"] += 1
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout=5.0)
            self._thread = None
        self.inner.disconnect()

    def _run(self) -> None:
        while True:
            pending = self._jobs.get()
            if pending is None:
                return
            try:
                self._done.put(self.inner.finish(pending))
            except BaseException as exc:  # noqa: BLE001 - raised by read(), as the inline camera would
                self._done.put(exc)

    def read(self) -> CameraFrame | None:
        pending = self.inner.take()
        if pending is None:
            return None
        previous = self._in_flight > 0
        self._jobs.put(pending)  # queued first: the worker starts on it while the previous one is collected
        self._in_flight += 1
        if not previous:
            return None
        got = self._done.get()
        self._in_flight -= 1
        if isinstance(got, BaseException):
            raise got
        return got

    def events(self) -> list[Event]:
        return self.inner.events() + super().events()

    def stats(self) -> Mapping[str, float]:
        return {**self.inner.stats(), **self._stats}
