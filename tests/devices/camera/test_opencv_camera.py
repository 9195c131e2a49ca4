"""The OpenCV webcam driver against a fake ``cv2.VideoCapture`` (OpenCV is not needed)."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest
import simplejpeg

from _live import poll
from pacavatar.devices.base import DeviceError, DeviceTimeout
from pacavatar.devices.camera.check import check_camera
from pacavatar.devices.camera.opencv import (
    CAP_PROP_FPS,
    CAP_PROP_FRAME_HEIGHT,
    CAP_PROP_FRAME_WIDTH,
    OpenCVCamera,
    OpenCVCameraConfig,
    opencv_capture,
)


class FakeWebcam:
    """A webcam that can be unplugged. ``gated``: a frame only when the test calls ``give()``."""

    def __init__(self, w=64, h=48, fps=100.0, gated=False):
        self.w, self.h, self.fps, self.gated = w, h, fps, gated
        self.plugged = True
        self.opened = 0
        self.props: dict[int, float] = {}
        self._gate = threading.Semaphore(0)
        self.n = 0

    def give(self, n=1):
        for _ in range(n):
            self._gate.release()

    def factory(self, device):
        self.opened += 1
        self.device = device
        return FakeCapture(self)


class FakeCapture:
    def __init__(self, cam: FakeWebcam):
        self.cam = cam
        self.released = False
        self._open = cam.plugged

    def isOpened(self):  # noqa: N802 - cv2.VideoCapture's own method name
        return self._open and not self.released

    def set(self, prop, value):
        self.cam.props[prop] = value
        return True

    def release(self):
        self.released = True

    def read(self):
        cam = self.cam
        if self.released or not self._open or not cam.plugged:
            time.sleep(0.002)
            return False, None
        if cam.gated:
            if not cam._gate.acquire(timeout=0.02):
                return False, None
        else:
            time.sleep(1.0 / cam.fps)
        cam.n += 1
        img = np.zeros((cam.h, cam.w, 3), np.uint8)
        img[..., 0] = 255  # pure blue in OpenCV's BGR order
        img[0, 0, 1] = cam.n % 256
        return True, img


def test_constructor_opens_nothing_and_needs_no_opencv():
    cam = FakeWebcam()
    OpenCVCamera(capture_factory=cam.factory)
    OpenCVCamera()  # default factory: cv2 is imported only by connect()
    assert cam.opened == 0


def test_missing_opencv_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)  # makes `import cv2` raise ImportError
    with pytest.raises(DeviceError, match=r"pip install 'pacavatar\[webcam\]'"):
        opencv_capture(0)
    with pytest.raises(DeviceError, match="webcam"):
        OpenCVCamera().connect()


def test_connect_sets_size_and_rate_and_frames_are_jpeg_rgb():
    cam = FakeWebcam(gated=True)
    cam.give()
    dev = OpenCVCamera(OpenCVCameraConfig(device="/dev/video7", include_rgb=True), capture_factory=cam.factory)
    dev.connect()
    try:
        assert cam.device == "/dev/video7"
        assert cam.props == {CAP_PROP_FRAME_WIDTH: 640, CAP_PROP_FRAME_HEIGHT: 480, CAP_PROP_FPS: 15.0}
        f = dev.read()
        assert f is not None and (f.width, f.height) == (64, 48) and f.seq == 1
        rgb = simplejpeg.decode_jpeg(f.jpeg)
        assert rgb[10, 10, 2] > 240 and rgb[10, 10, 0] < 15  # blue stays blue: BGR handled
        assert f.rgb[10, 10].tolist() == [0, 0, 255]
        assert dev.read() is None  # no new frame yet
        cam.give()
        assert poll(lambda: dev.stats()["frames"] == 2)
        f2 = dev.read()
        assert f2 is not None and f2.seq == 2 and f2.t_s >= f.t_s
    finally:
        dev.disconnect()


def test_only_the_newest_frame_is_kept():
    cam = FakeWebcam(gated=True)
    cam.give()
    dev = OpenCVCamera(capture_factory=cam.factory)
    dev.connect()
    try:
        assert dev.read().seq == 1
        cam.give(5)
        assert poll(lambda: dev.stats()["frames"] == 6)
        f = dev.read()
        assert f.seq == 6
        assert dev.stats()["overwritten"] == 4
        assert dev.read() is None
    finally:
        dev.disconnect()


def test_camera_that_will_not_open():
    cam = FakeWebcam()
    cam.plugged = False
    dev = OpenCVCamera(capture_factory=cam.factory)
    with pytest.raises(DeviceError, match="could not be opened"):
        dev.connect()


def test_camera_that_gives_no_first_frame_times_out():
    cam = FakeWebcam(gated=True)
    dev = OpenCVCamera(OpenCVCameraConfig(open_timeout_ms=100), capture_factory=cam.factory)
    with pytest.raises(DeviceTimeout, match="no frame within 100 ms"):
        dev.connect()


def test_unplugged_camera_is_reported_and_reconnected_with_backoff():
    cam = FakeWebcam(fps=200.0)
    cfg = OpenCVCameraConfig(stall_timeout_ms=80, reconnect_backoff_ms=20, reconnect_backoff_max_ms=80)
    dev = OpenCVCamera(cfg, capture_factory=cam.factory)
    dev.connect()
    try:
        assert poll(lambda: dev.read() is not None)
        cam.plugged = False
        assert poll(lambda: dev.stats()["lost"] == 1)
        opened_at_loss = cam.opened
        time.sleep(0.4)  # let a few reconnect attempts fail: backoff 20, 40, 80, 80... ms
        attempts = cam.opened - opened_at_loss
        assert 2 <= attempts <= 8  # with backoff, not a busy loop
        kinds = [e.kind for e in dev.events()]
        assert kinds == ["camera.lost"]
        cam.plugged = True
        assert poll(lambda: dev.stats()["reconnects"] == 1)
        assert read_within(dev) is not None
        assert [e.kind for e in dev.events()] == ["camera.reconnected"]
    finally:
        dev.disconnect()


def read_within(dev, timeout_s=3.0):
    got = []
    poll(lambda: bool(got.append(dev.read()) or got[-1] is not None), timeout_s)
    return got[-1]


def test_disconnect_is_idempotent_and_reconnect_continues_seq():
    cam = FakeWebcam(fps=200.0)
    dev = OpenCVCamera(capture_factory=cam.factory)
    dev.connect()
    first = read_within(dev)
    assert first is not None
    dev.disconnect()
    dev.disconnect()
    assert dev.read() is None
    dev.connect()
    try:
        again = read_within(dev)
        assert again is not None and again.seq > first.seq  # a frame is never handed out twice
    finally:
        dev.disconnect()


def test_conformance():
    cam = FakeWebcam(fps=30.0)
    dev = OpenCVCamera(capture_factory=cam.factory)
    out = check_camera(dev, time.sleep, duration_s=0.6)
    assert out["frames"] >= 5
