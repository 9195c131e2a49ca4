"""The pipelined simulated camera: the inline camera's frames, made on a worker, one slot late."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.clock import SimClock
from pacavatar.devices.camera.pipelined import PipelinedCamera
from pacavatar.devices.camera.sim import SimCamera, SimCameraConfig


def scene(clock):
    """A frame that shows the moment it was taken (prepare) whenever it is made."""

    def prepare():
        t = clock.now()
        return lambda: np.full((24, 32, 3), round(t * 100) % 256, np.uint8)

    return prepare


def frames(cam, clock, n=120, dt=0.01):
    out = []
    cam.connect()
    for _ in range(n):
        f = cam.read()
        out.append((clock.now(), f))
        clock.advance(dt)
    cam.disconnect()
    return out


def test_same_frames_as_inline_one_frame_period_later():
    c1, c2 = SimClock(), SimClock()
    inline = frames(SimCamera(lambda: None, c1, prepare=scene(c1)), c1)
    pipe_cam = PipelinedCamera(SimCamera(lambda: None, c2, SimCameraConfig(include_rgb=True), prepare=scene(c2)))
    piped = frames(pipe_cam, c2)
    got_inline = [(now, f) for now, f in inline if f is not None]
    got_piped = [(now, f) for now, f in piped if f is not None]
    assert len(got_inline) == 18 and len(got_piped) == 17  # the last one was still in the worker
    assert pipe_cam.stats()["dropped_at_disconnect"] == 1
    for (t_in, a), (t_out, b) in zip(got_inline, got_piped, strict=False):
        # the frame keeps its capture time, number and bytes; it is handed out at the next slot
        assert (b.t_s, b.seq, b.jpeg) == (a.t_s, a.seq, a.jpeg) and np.array_equal(a.rgb, b.rgb)
        assert t_out == pytest.approx(t_in + 1 / 15, abs=0.011)
    # what a frame shows was fixed when it was taken, not when the worker made it
    assert [int(f.rgb[0, 0, 0]) for _, f in got_piped[:3]] == [0, 7, 14]


def test_a_failed_frame_raises_from_the_next_read():
    clock = SimClock()

    def prepare():
        return lambda: np.zeros((4, 4), np.uint8)  # not RGB

    cam = PipelinedCamera(SimCamera(lambda: None, clock, prepare=prepare))
    cam.connect()
    assert cam.read() is None
    clock.advance(0.1)
    with pytest.raises(ValueError, match="uint8 RGB"):
        cam.read()
    cam.disconnect()


def test_needs_a_camera_that_takes_its_frames():
    with pytest.raises(ValueError, match="prepare"):
        PipelinedCamera(SimCamera(lambda: np.zeros((4, 4, 3), np.uint8), SimClock()))


def test_frames_the_worker_never_started_are_made_by_read(monkeypatch):
    monkeypatch.setattr(PipelinedCamera, "_run", lambda self: None)  # a worker that never gets the CPU
    c1, c2 = SimClock(), SimClock()
    inline = [f for _, f in frames(SimCamera(lambda: None, c1, prepare=scene(c1)), c1) if f is not None]
    cam = PipelinedCamera(SimCamera(lambda: None, c2, prepare=scene(c2)))
    piped = [f for _, f in frames(cam, c2) if f is not None]
    assert [(f.t_s, f.jpeg) for f in piped] == [(f.t_s, f.jpeg) for f in inline[:-1]]
    assert cam.stats()["made_inline"] == len(piped) == 17


@pytest.mark.parametrize("threaded", [True, False])
def test_on_made_sees_each_frame_where_it_is_made_before_it_is_handed_out(threaded):
    import threading

    clock = SimClock()
    seen = []
    cam = PipelinedCamera(
        SimCamera(lambda: None, clock, SimCameraConfig(include_rgb=True), prepare=scene(clock)),
        threaded=threaded,
        on_made=lambda f: seen.append((f, threading.current_thread().name)),
    )
    out = [f for _, f in frames(cam, clock) if f is not None]
    made = {id(f) for f, _ in seen}
    assert len(out) == 17 and all(id(f) in made for f in out)  # every frame handed out was seen first
    here = sum(name == threading.current_thread().name for _, name in seen)
    on_worker = sum(name == f"{cam.name}-pipeline" for _, name in seen)
    if threaded:  # on the worker, but for the frames read() made itself (a busy machine)
        assert on_worker + here == len(seen) and here == cam.stats()["made_inline"]
    else:
        assert here == len(seen)
