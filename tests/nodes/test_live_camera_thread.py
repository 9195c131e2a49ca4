"""Issue 13 item 4: the live robot's simulated camera renders off the control loop's thread."""

from __future__ import annotations

import threading
import time

from pacavatar.bus import keys
from pacavatar.devices.camera.threaded import ThreadedCamera
from pacavatar.msgs import CameraFrame
from pacavatar.nodes.live import RobotRunner
from pacavatar.nodes.live_config import RobotLiveConfig


def test_the_simulated_camera_renders_on_its_own_thread() -> None:
    r = RobotRunner(RobotLiveConfig(lidar="none", camera="sim"))
    r.build()
    cam = r.node.camera
    assert isinstance(cam, ThreadedCamera)
    render_threads: list[str] = []
    prepare = cam.inner._prepare  # the world's two-step renderer, as the SimCamera holds it
    assert prepare is not None

    def traced_prepare():
        make = prepare()  # the frame's pose and noise, taken now

        def traced_make():  # the rendering itself
            render_threads.append(threading.current_thread().name)
            return make()

        return traced_make

    cam.inner._prepare = traced_prepare
    frames: list[CameraFrame] = []
    r.node.publish = lambda topic, msg: frames.append(msg) if topic == keys.CAMERA_IMAGE else None
    cam.connect()
    try:
        t_end = time.monotonic() + 60.0  # (a cold numba cache compiles the renderer on the first frame)
        while time.monotonic() < t_end and len(frames) < 5:
            r.clock.sync()
            r.node.tick_camera()  # what the loop does at the lidar rate
            time.sleep(0.01)
    finally:
        cam.disconnect()
    assert len(frames) >= 3 and all(isinstance(f, CameraFrame) and f.jpeg for f in frames)
    assert [f.seq for f in frames] == sorted({f.seq for f in frames})
    assert render_threads and threading.current_thread().name not in render_threads
