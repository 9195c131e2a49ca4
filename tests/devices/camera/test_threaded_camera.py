"""A camera whose frames are made on a thread of their own (issue 13 item 4): it passes the camera
checks, its read() never waits for a frame being made, and a failing inner camera is counted."""

from __future__ import annotations

import threading
import time

import numpy as np

from _live import poll
from pacavatar.clock import SimClock
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.camera.check import check_camera
from pacavatar.devices.camera.sim import SimCamera
from pacavatar.devices.camera.threaded import ThreadedCamera
from pacavatar.msgs import CameraFrame


def _image() -> np.ndarray:
    img = np.zeros((24, 32, 3), np.uint8)
    img[..., 0] = 200
    return img


def test_passes_the_camera_checks():
    clock = SimClock()
    cam = ThreadedCamera(SimCamera(_image, clock), clock.now, poll_s=0.002)

    def advance(dt: float) -> None:
        made = cam.stats().get("frames_made", 0)
        clock.advance(dt)
        poll(lambda: cam.stats()["frames_made"] > made, 2.0)  # the thread's frame for this instant

    res = check_camera(cam, advance, duration_s=1.0, step_s=0.1, min_frames=8)
    assert res["frames"] >= 8


class _SlowCamera(Camera):
    """Takes 0.2 s per frame (a slow render), or raises while ``fail`` is set."""

    name = "camera.slow"

    def __init__(self) -> None:
        super().__init__()
        self.seq = 0
        self.fail = threading.Event()

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def read(self) -> CameraFrame | None:
        if self.fail.is_set():
            raise OSError("render failed")
        time.sleep(0.2)
        self.seq += 1
        return CameraFrame(t_s=0.1 * self.seq, width=32, height=24, jpeg=b"\xff\xd8", seq=self.seq)


def test_read_never_waits_for_the_frame_being_made():
    inner = _SlowCamera()
    cam = ThreadedCamera(inner, time.monotonic, poll_s=0.001)
    cam.connect()
    try:
        worst, seqs = 0.0, []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            t0 = time.perf_counter()
            f = cam.read()
            worst = max(worst, time.perf_counter() - t0)
            if f is not None:
                seqs.append(f.seq)
            time.sleep(0.005)
        assert worst < 0.1  # a read that waited for a frame would take up to the 0.2 s render
        assert len(seqs) >= 2 and seqs == sorted(set(seqs))  # each frame once, in order
    finally:
        cam.disconnect()
    assert cam.read() is None


def test_failures_are_counted_reported_once_and_retried():
    inner = _SlowCamera()
    inner.fail.set()
    cam = ThreadedCamera(inner, lambda: 7.0, poll_s=0.001)
    cam.connect()
    try:
        assert poll(lambda: cam.stats()["read_errors"] >= 5, 5.0)
        evs = cam.events()
        assert [e.kind for e in evs] == ["camera.error"] and evs[0].t_s == 7.0 and "render failed" in evs[0].detail
        inner.fail.clear()
        assert poll(lambda: cam.read() is not None, 5.0)  # frames again after the failures
    finally:
        cam.disconnect()
