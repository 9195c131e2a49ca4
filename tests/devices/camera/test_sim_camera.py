"""The simulated camera: rate on the session clock, JPEG round trip, skipped frames."""

from __future__ import annotations

import numpy as np
import pytest
import simplejpeg

from pacavatar.clock import SimClock
from pacavatar.devices.camera.check import ConformanceError, check_camera
from pacavatar.devices.camera.sim import SimCamera, SimCameraConfig


def gradient(h=48, w=64):
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    img[..., 1] = np.linspace(0, 255, h, dtype=np.uint8)[:, None]
    img[..., 2] = 40
    return img


def test_frames_at_the_camera_rate():
    clock = SimClock()
    renders = []

    def render():
        renders.append(clock.now())
        return gradient()

    cam = SimCamera(render, clock)
    cam.connect()
    frames = []
    for _ in range(200):  # 2 s read at 100 Hz
        f = cam.read()
        if f is not None:
            frames.append(f)
        clock.advance(0.01)
    assert len(frames) == 30  # 15 Hz
    assert len(renders) == 30
    assert [f.seq for f in frames] == list(range(1, 31))
    assert np.allclose(np.diff([f.t_s for f in frames]), 1 / 15, atol=0.011)
    assert cam.stats() == {"frames": 30, "skipped": 0}


def test_jpeg_round_trip_and_rgb():
    clock = SimClock()
    img = gradient()
    cam = SimCamera(lambda: img, clock, SimCameraConfig(jpeg_quality=95, include_rgb=True))
    cam.connect()
    f = cam.read()
    assert f is not None and (f.width, f.height) == (64, 48)
    back = simplejpeg.decode_jpeg(f.jpeg)
    assert np.abs(back.astype(int) - img.astype(int)).mean() < 3.0  # RGB order kept
    assert np.array_equal(f.rgb, img) and f.rgb is not img
    assert cam.read() is None  # nothing new without time passing


def test_a_prepared_frame_keeps_the_array_made_for_it_and_a_rendered_one_a_copy():
    """``prepare``'s functions make a new array each (``CameraRenderer.prepare``): the frame keeps it
    (no 1-MB copy on the camera's thread); ``render`` may hand out a buffer it reuses: copied."""
    clock = SimClock()
    made: list[np.ndarray] = []

    def prepare():
        def make():
            made.append(gradient())
            return made[-1]

        return make

    img = gradient()
    for cam, owned in ((SimCamera(lambda: img, clock, prepare=prepare), True), (SimCamera(lambda: img, clock), False)):
        cam.connect()
        pending = cam.take()
        assert pending is not None and pending.owned is owned
        f = cam.finish(pending)
        assert f.rgb is not None and np.array_equal(f.rgb, img)
        assert (f.rgb is made[-1]) if owned else (f.rgb is not img)
    assert len(made) == 1


def test_slow_reader_gets_the_newest_frame_and_skips_are_counted():
    clock = SimClock()
    cam = SimCamera(gradient, clock)
    cam.connect()
    assert cam.read() is not None
    clock.advance(1.0)  # 15 frame periods
    f = cam.read()
    assert f is not None and f.t_s == pytest.approx(1.0)
    assert cam.stats()["skipped"] == 14


def test_bad_render_is_refused():
    clock = SimClock()
    cam = SimCamera(lambda: np.zeros((4, 4), np.uint8), clock)
    cam.connect()
    with pytest.raises(ValueError, match="uint8 RGB"):
        cam.read()


def test_not_connected_reads_none():
    cam = SimCamera(gradient, SimClock())
    assert cam.read() is None


def test_conformance():
    clock = SimClock()
    cam = SimCamera(gradient, clock, SimCameraConfig(include_rgb=True))
    out = check_camera(cam, clock.advance, duration_s=2.0)
    assert out["frames"] == pytest.approx(30, abs=1)


def test_check_catches_a_camera_that_repeats_frames():
    clock = SimClock()

    class Repeating(SimCamera):
        def read(self):
            f = super().read()
            self._last = f or getattr(self, "_last", None)
            return self._last

    with pytest.raises(ConformanceError, match="twice"):
        check_camera(Repeating(gradient, clock), clock.advance)


def test_check_catches_a_frame_whose_size_lies():
    import dataclasses

    clock = SimClock()

    class Lying(SimCamera):
        def read(self):
            f = super().read()
            return None if f is None else dataclasses.replace(f, width=f.width + 1)

    with pytest.raises(ConformanceError, match="JPEG is 64x48, frame says 65x48"):
        check_camera(Lying(gradient, clock), clock.advance)


def test_check_catches_too_few_frames():
    clock = SimClock()  # never advanced: only the frame at t = 0 is due
    with pytest.raises(ConformanceError, match="only 1 frames"):
        check_camera(SimCamera(gradient, clock), lambda dt: None, min_frames=2)


def test_jpeg_settings_are_checked_and_used():
    clock = SimClock()
    with pytest.raises(ValueError, match="jpeg_quality"):
        SimCamera(gradient, clock, SimCameraConfig(jpeg_quality=0))
    with pytest.raises(ValueError, match="jpeg_subsampling"):
        SimCamera(gradient, clock, SimCameraConfig(jpeg_subsampling="423"))
    rng = np.random.default_rng(0)
    noisy = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    sizes = {}
    for sub in ("444", "420"):
        cam = SimCamera(lambda: noisy, clock, SimCameraConfig(jpeg_subsampling=sub))
        cam.connect()
        sizes[sub] = len(cam.read().jpeg)
    assert sizes["420"] < 0.8 * sizes["444"]  # a quarter of the chroma samples
