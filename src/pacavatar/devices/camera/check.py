"""A conformance check for cameras (as Gymnasium's ``check_env``), run on every camera.

``check_camera(cam, advance)`` connects ``cam``, lets time pass with ``advance(dt_s)`` (advance a
``SimClock`` or wait for a capture thread) and checks what the ``Camera`` interface promises:
``read()`` gives a ``CameraFrame`` or None, never the same frame twice (``seq`` grows), frames in
time order, JPEG bytes that decode to the announced size, raw RGB (when present) of that size;
counters that only grow, events as ``Event``; ``disconnect()`` twice; None after it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import simplejpeg

from pacavatar.devices._conformance import ConformanceError, check_events, check_stats
from pacavatar.devices._conformance import require as _require
from pacavatar.devices.camera.base import Camera
from pacavatar.msgs import CameraFrame

__all__ = ["ConformanceError", "check_camera"]


def _check_frame(f: CameraFrame) -> None:
    _require(isinstance(f, CameraFrame), f"read() gave a {type(f).__name__}, not a CameraFrame or None")
    _require(f.jpeg is not None or f.rgb is not None, "a frame carries neither JPEG nor RGB")
    _require(f.width > 0 and f.height > 0, f"frame size {f.width}x{f.height}")
    if f.jpeg is not None:
        _require(isinstance(f.jpeg, bytes) and f.jpeg[:2] == b"\xff\xd8", "jpeg is not JPEG bytes (no SOI)")
        h, w, _, _ = simplejpeg.decode_jpeg_header(f.jpeg)
        _require((w, h) == (f.width, f.height), f"JPEG is {w}x{h}, frame says {f.width}x{f.height}")
        img = simplejpeg.decode_jpeg(f.jpeg)
        _require(img.shape == (f.height, f.width, 3), f"JPEG decodes to {img.shape}")
    if f.rgb is not None:
        _require(
            isinstance(f.rgb, np.ndarray) and f.rgb.shape == (f.height, f.width, 3) and f.rgb.dtype == np.uint8,
            f"rgb is {getattr(f.rgb, 'shape', None)} {getattr(f.rgb, 'dtype', None)}, "
            f"not ({f.height}, {f.width}, 3) uint8",
        )


def check_camera(
    cam: Camera,
    advance: Callable[[float], None],
    duration_s: float = 1.0,
    step_s: float = 0.05,
    min_frames: int = 1,
) -> dict[str, int]:
    """Check ``cam`` for ``duration_s`` in steps of ``step_s``; returns ``{"frames", "none", "events"}``."""
    _require(isinstance(cam, Camera), f"{type(cam).__name__} is not a Camera")
    cam.connect()
    try:
        stats = check_stats({}, cam.stats())
        last_seq = -math.inf
        last_t = -math.inf
        frames = nones = n_events = 0
        spent = 0.0
        while spent < duration_s - 1e-12:
            advance(step_s)
            spent += step_s
            for _ in range(2):  # a second read at once must not hand out the same frame again
                f = cam.read()
                if f is None:
                    nones += 1
                    continue
                _check_frame(f)
                _require(f.seq > last_seq, f"frame seq {f.seq} after {last_seq}: a frame handed out twice")
                _require(math.isfinite(f.t_s) and f.t_s >= last_t, f"frame time {f.t_s} after {last_t}")
                last_seq, last_t = f.seq, f.t_s
                frames += 1
            n_events += check_events(cam.events())
            stats = check_stats(stats, cam.stats())
        _require(frames >= min_frames, f"only {frames} frames in {duration_s} s (wanted {min_frames})")
    finally:
        cam.disconnect()
    cam.disconnect()  # idempotent
    _require(cam.read() is None, "read() after disconnect() must return None")
    return {"frames": frames, "none": nones, "events": n_events}
