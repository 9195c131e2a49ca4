"""The simulated camera: renders the simulated world at the camera rate and JPEG-encodes it.

``render()`` returns the world as the avatar's webcam would see it now, an (h, w, 3) uint8 RGB
image. ``read()`` renders at most once per frame period (15 Hz by default) on the session clock and
returns that frame, or None when no new frame is due. When reads are further apart than a frame
period the frames in between are never rendered; they are counted in ``stats()["skipped"]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacavatar.clock import Clock
from pacavatar.devices.camera.base import Camera
from pacavatar.devices.camera.jpeg import check_jpeg_settings, encode_rgb_jpeg
from pacavatar.msgs import CameraFrame

__all__ = ["PendingFrame", "SimCamera", "SimCameraConfig"]


@dataclass(frozen=True, slots=True)
class SimCameraConfig:
    rate_hz: float = 15.0
    jpeg_quality: int = 80  # 1..100
    # chroma subsampling: "420" is what webcams send (encodes 1.7x faster and 30 % smaller than
    # "444", bench_camera_jpeg.py); in-process perception reads the raw image (``include_rgb``)
    jpeg_subsampling: str = "420"
    # also hand out the raw image, so in-process perception (the simulated person at the display)
    # needs no decoding; the wire codec sends only the JPEG (bus/codec.py)
    include_rgb: bool = True


@dataclass(frozen=True, slots=True)
class PendingFrame:
    """A frame that is due (``SimCamera.take``): its time and number, and ``make()`` -> the RGB image;
    ``owned``: ``make()`` returns a new array, which the frame keeps as it is (no copy)."""

    t_s: float
    seq: int
    make: Callable[[], np.ndarray]
    owned: bool = False


class SimCamera(Camera):
    name = "camera.sim"

    def __init__(
        self,
        render: Callable[[], np.ndarray],
        clock: Clock,
        config: SimCameraConfig | None = None,
        prepare: Callable[[], Callable[[], np.ndarray]] | None = None,
    ) -> None:
        super().__init__()
        self.config = config or SimCameraConfig()
        check_jpeg_settings(self.config.jpeg_quality, self.config.jpeg_subsampling)
        if self.config.rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self._render = render
        # render in two steps (World.prepare_camera): see take(); each function prepare() returns makes
        # a new array, which the frame keeps (render()'s image is copied: it may be a buffer reused)
        self._prepare = prepare
        self._clock = clock
        self._connected = False
        self._seq = 0
        self._next_slot = 0  # index of the next frame period to deliver
        self._t0 = 0.0
        self._stats = {"frames": 0, "skipped": 0}

    def connect(self) -> None:
        self._t0 = self._clock.now()
        self._next_slot = 0
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def stats(self) -> dict[str, float]:
        return dict(self._stats)

    @property
    def prepares(self) -> bool:
        """Whether ``take()`` fixes what the frame shows (built with ``prepare``), so ``finish`` may
        make it later on another thread (``pipelined.py``)."""
        return self._prepare is not None

    def read(self) -> CameraFrame | None:
        pending = self.take()
        return None if pending is None else self.finish(pending)

    def take(self) -> PendingFrame | None:
        """``read()``'s first half, on the caller's thread: None when no frame is due, else the
        frame due now, its time, number and what it shows taken now (the pose and noise, with
        ``prepare``), made by ``finish``."""
        if not self._connected:
            return None
        now = self._clock.now()
        period = 1.0 / self.config.rate_hz
        # the newest frame period begun by now; the tolerance absorbs clocks rounded to the
        # microsecond (a 15 Hz tick at 133333 us is the start of period 2, not the end of period 1)
        slot = math.floor((now - self._t0) / period + 1e-4)
        if slot < self._next_slot:
            return None
        self._stats["skipped"] += slot - self._next_slot
        self._next_slot = slot + 1
        self._seq += 1
        self._stats["frames"] += 1
        if self._prepare is not None:  # (prepare's functions make a new array each: the frame keeps it)
            return PendingFrame(t_s=now, seq=self._seq, make=self._prepare(), owned=True)
        return PendingFrame(t_s=now, seq=self._seq, make=self._render)

    def finish(self, pending: PendingFrame) -> CameraFrame:
        """``read()``'s second half: render and encode the frame ``take()`` returned (thread-safe:
        it touches nothing of the camera's but its settings)."""
        rgb = pending.make()
        if not (isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.dtype == np.uint8):
            raise ValueError(
                f"render() must return an (h, w, 3) uint8 RGB image, got "
                f"{getattr(rgb, 'shape', None)} {getattr(rgb, 'dtype', type(rgb).__name__)}"
            )
        h, w = rgb.shape[:2]
        return CameraFrame(
            t_s=pending.t_s,
            width=w,
            height=h,
            jpeg=encode_rgb_jpeg(rgb, self.config.jpeg_quality, self.config.jpeg_subsampling),
            rgb=(rgb if pending.owned else rgb.copy()) if self.config.include_rgb else None,
            seq=pending.seq,
        )
