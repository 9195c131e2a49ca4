"""A public conformance check for any :class:`PressureMat`, in the manner of Gymnasium's check_env.

    from pacavatar.devices.pressure_mat.check import check_pressure_mat
    report = check_pressure_mat(mat, advance=clock.advance)      # raises ConformanceError

``advance(dt_s)`` must let ``dt_s`` seconds pass for the mattress (advance a ``SimClock``, or
``time.sleep`` for a live device). The check connects, reads for ``duration_s``, checks every
frame and counter, disconnects twice, reads after disconnecting, and connects again.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from pacavatar.devices._conformance import ConformanceError, check_events, check_stats
from pacavatar.devices._conformance import require as _require
from pacavatar.devices.pressure_mat.base import PressureMat
from pacavatar.msgs import N_FSR, PressureFrame

__all__ = ["ConformanceError", "check_pressure_mat"]

RATE_MIN_HZ = 10
RATE_MAX_HZ = 200


def _expected_rate(mat: PressureMat) -> float | None:
    rate = getattr(mat, "rate_hz", None)
    if rate is None:
        rate = getattr(getattr(mat, "config", None), "rate_hz", None)
    return float(rate) if rate is not None else None


def _check_frames(frames: list, where: str) -> None:
    _require(isinstance(frames, list), f"read() must return a list, {where} it returned {type(frames).__name__}")
    for f in frames:
        _require(isinstance(f, PressureFrame), f"read() must return PressureFrames, {where} got {type(f).__name__}")
        c = f.counts
        _require(isinstance(c, np.ndarray), f"PressureFrame.counts must be a numpy array ({where})")
        _require(c.shape == (N_FSR,), f"PressureFrame.counts must have shape (16,), got {c.shape} ({where})")
        _require(c.dtype == np.uint16, f"PressureFrame.counts must be uint16, got {c.dtype} ({where})")
        _require(int(c.max()) <= 4095, f"raw counts are 12-bit (0..4095), got {int(c.max())} ({where})")
        _require(
            isinstance(f.t_s, float) and math.isfinite(f.t_s), f"PressureFrame.t_s must be a finite float ({where})"
        )
        _require(isinstance(f.seq, int), f"PressureFrame.seq must be an int ({where})")
        _require(isinstance(f.board_time_us, int), f"PressureFrame.board_time_us must be an int ({where})")


def _check_order(frames: list[PressureFrame]) -> None:
    for a, b in zip(frames, frames[1:]):
        _require(b.t_s >= a.t_s, f"frames must come oldest first: t_s {b.t_s} after {a.t_s}")
        _require(b.seq > a.seq, f"seq must increase from frame to frame: {b.seq} after {a.seq}")
        _require(
            b.board_time_us > a.board_time_us,
            f"board_time_us must increase (wraps unwrapped): {b.board_time_us} after {a.board_time_us}",
        )


def check_pressure_mat(
    mat: PressureMat, advance: Callable[[float], None], duration_s: float = 0.5, steps: int = 10
) -> dict:
    """Check ``mat`` against the PressureMat contract; returns a small report, raises
    :class:`ConformanceError` on the first broken rule."""
    _require(isinstance(mat, PressureMat), f"{type(mat).__name__} is not a PressureMat")
    rate = _expected_rate(mat)
    mat.connect()
    try:
        _check_frames(mat.read(), "right after connect()")
        stats0 = mat.stats()
        frames: list[PressureFrame] = []
        for _ in range(steps):
            advance(duration_s / steps)
            got = mat.read()
            _check_frames(got, "while streaming")
            frames += got
        _check_order(frames)
        n = len(frames)
        lo_hz, hi_hz = (rate * 0.5, rate * 1.5) if rate else (RATE_MIN_HZ * 0.5, RATE_MAX_HZ * 1.5)
        _require(
            lo_hz * duration_s <= n <= hi_hz * duration_s + 2,
            f"{n} frames in {duration_s} s: expected {lo_hz:.0f}..{hi_hz:.0f} frames/s",
        )
        span_t = frames[-1].t_s - frames[0].t_s
        span_board = (frames[-1].board_time_us - frames[0].board_time_us) * 1e-6
        _require(
            abs(span_t - span_board) <= 0.2 * span_board + 0.05,
            f"t_s spans {span_t:.3f} s but board time spans {span_board:.3f} s over the same frames",
        )
        # no frame twice: what read() returns next is newer than what it returned already
        again = mat.read()
        _check_frames(again, "on a second read")
        _require(all(f.seq > frames[-1].seq for f in again), "read() returned a frame it had already returned")
        check_events(mat.events())
        check_stats(stats0, mat.stats())
    finally:
        mat.disconnect()
    mat.disconnect()  # idempotent
    advance(duration_s / steps)
    after = mat.read()
    _require(after == [], f"read() after disconnect() must return [], got {len(after)} frames")
    # connect again: the device comes back
    mat.connect()
    try:
        again_frames: list[PressureFrame] = []
        for _ in range(4):
            advance(duration_s / steps)
            again_frames += mat.read()
        _check_frames(again_frames, "after connecting again")
        _require(len(again_frames) > 0, "no frames after connect() following disconnect()")
        _require(again_frames[0].t_s >= frames[-1].t_s, "t_s went back after connecting again")
    finally:
        mat.disconnect()
    return {"frames": n, "rate_hz": n / duration_s, "stats": mat.stats()}
