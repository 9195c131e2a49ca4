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
session. A frame the worker has not started on by the time it is due is made by ``read()`` itself
(``stats()["made_inline"]``: a busy machine; the same bytes either way). The frame still in the
pipeline at ``disconnect()`` is never handed out (``stats()["dropped_at_disconnect"]``).
``threaded=False`` (``SessionConfig.threads = 1``) starts no worker: each frame is made by the
``read()`` that hands it out, one slot after it was taken, so the session runs on one core and
sees the same frames at the same times. ``on_made(frame)`` (optional) is called where each frame
is made, before it is handed out: work that is a pure function of the frame (the simulated person's
line tracking, ``nodes/assembly.py``) runs there too, on the second core when the worker made it.

The live robot has its own wall-clock version (``threaded.py``, the newest frame, no waiting).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping

from pacavatar.devices.camera.base import Camera
from pacavatar.devices.camera.sim import PendingFrame, SimCamera
from pacavatar.msgs import CameraFrame, Event

__all__ = ["PipelinedCamera"]


class _Job:
    """One frame in the pipeline: made by whoever claims it first (the worker, or ``read()`` when
    the worker has not started on it by the time it is due). Two plain locks per frame instead of an
    ``Event`` and a shared claim lock (the ``Event`` and its ``Condition`` cost the session's thread
    more Python per frame): ``claim`` is taken, never released, by the one who makes it; ``done`` is
    held from the start and released once ``result`` is set."""

    __slots__ = ("pending", "claim", "result", "done")

    def __init__(self, pending: PendingFrame) -> None:
        self.pending = pending
        self.claim = threading.Lock()
        self.result: CameraFrame | BaseException | None = None
        self.done = threading.Lock()
        self.done.acquire()


class PipelinedCamera(Camera):
    """``PipelinedCamera(inner)``: ``inner``'s frames (a ``SimCamera`` built with ``prepare``),
    made on a worker thread (none with ``threaded=False``: by ``read()``) and handed out at the next
    frame slot."""

    def __init__(
        self, inner: SimCamera, threaded: bool = True, on_made: Callable[[CameraFrame], None] | None = None
    ) -> None:
        super().__init__()
        if not inner.prepares:
            raise ValueError("PipelinedCamera needs a SimCamera built with prepare= (the frame taken at its slot)")
        self.inner = inner
        self.name = inner.name
        self.threaded = threaded
        self.on_made = on_made
        self._jobs: queue.SimpleQueue[_Job | None] = queue.SimpleQueue()
        self._in_flight: _Job | None = None
        self._thread: threading.Thread | None = None
        self._stats = {"made_inline": 0, "dropped_at_disconnect": 0}

    def connect(self) -> None:
        self.inner.connect()
        if self._thread is None and self.threaded:
            # a daemon thread: the report's figure worker forks only when every other thread is one
            self._thread = threading.Thread(target=self._run, name=f"{self.name}-pipeline", daemon=True)
            self._thread.start()

    def disconnect(self) -> None:
        if self._in_flight is not None:  # never handed out
            if not self._in_flight.claim.acquire(blocking=False):  # the worker is making it: wait for it
                self._in_flight.done.acquire()
            self._in_flight = None
            self._stats["dropped_at_disconnect"] += 1
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout=5.0)
            self._thread = None
        self.inner.disconnect()

    def _make(self, job: _Job) -> None:
        try:
            frame = self.inner.finish(job.pending)
            if self.on_made is not None:
                self.on_made(frame)
            job.result = frame
        except BaseException as exc:  # noqa: BLE001 - raised by read(), as the inline camera would
            job.result = exc
        job.done.release()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            if job.claim.acquire(blocking=False):
                self._make(job)

    def read(self) -> CameraFrame | None:
        pending = self.inner.take()
        if pending is None:
            return None
        previous, self._in_flight = self._in_flight, _Job(pending)
        if self._thread is not None:
            self._jobs.put(self._in_flight)  # queued first: the worker may start on it at once
        if previous is None:
            return None
        if previous.claim.acquire(blocking=False):  # no worker, or it never got to it (a busy machine): made here
            if self._thread is not None:
                self._stats["made_inline"] += 1
            self._make(previous)  # the same bytes
        previous.done.acquire()
        got = previous.result
        if isinstance(got, BaseException):
            raise got
        assert got is not None
        return got

    def events(self) -> list[Event]:
        return self.inner.events() + super().events()

    def stats(self) -> Mapping[str, float]:
        return {**self.inner.stats(), **self._stats}
