"""Gaze -> fixations -> attentional points: the Tobii I-VT fixation filter, pure.

The steps and their defaults are those of the Tobii I-VT "Fixation" filter (Olsen 2012, "The Tobii
I-VT Fixation Filter"; defaults as listed in ``shared/protocols/gaze.md``):

1. gap fill-in: invalid runs whose hole is at most ``gap_fill_max_ms`` (75 ms) are linearly
   interpolated between the valid samples on either side;
2. eye selection: "average" -- done by the gaze source, a ``GazeSample`` already is one point;
3. noise reduction: moving median over ``noise_window_samples`` (3) samples, per axis;
4. velocity calculator: angular velocity (deg/s) between the first and last sample of a window of
   ``velocity_window_ms`` (20 ms) centred on each sample;
5. I-VT classifier: velocity below ``velocity_threshold_degps`` (30 deg/s) -> fixation sample,
   otherwise saccade sample; samples with no velocity (invalid) are "unknown";
6. merge adjacent fixations: consecutive fixations separated by at most ``merge_max_gap_ms``
   (75 ms) whose centroids lie within ``merge_max_angle_deg`` (0.5 deg) become one;
7. discard short fixations: fixations shorter than ``discard_min_duration_ms`` (60 ms) are dropped.

Gaze points are normalised to the display ((0, 0) top-left, (1, 1) bottom-right); angles need the
display's size and the viewing distance (``DisplayGeometry``): the eye is taken to sit on the normal
through the display centre at ``viewing_distance_mm`` (600 mm when the eye's z is unknown, as in
``tobii-ivt-filter``).

Outputs: ``Fixation`` (start, end, centroid); attentional points (fixation centroids weighted by
their duration); a dwell heat map over the display on a grid.

``ivt_fixations(samples, config)`` is the batch filter; ``IVTFilter`` is the incremental one for
live use (feed samples as they come, get fixations once no later sample can change them). Both run
the same code, so they give the same fixations for the same samples.
"""

from __future__ import annotations

import itertools
import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from pacavatar.msgs import DisplayGeometry, Fixation, GazeSample  # messages; re-exported here
from pacavatar.perceive import _gaze_kernels as _gk

__all__ = [
    "AttentionalPoint",
    "DisplayGeometry",
    "Fixation",
    "IVTConfig",
    "IVTFilter",
    "SampleClass",
    "angle_between_deg",
    "attention_centroid",
    "attentional_points",
    "classify_samples",
    "dwell_heatmap",
    "ivt_fixations",
]


@dataclass(frozen=True, slots=True)
class IVTConfig:
    """Tobii I-VT "Fixation" defaults (``gaze.md``)."""

    geometry: DisplayGeometry = field(default_factory=DisplayGeometry)
    gap_fill_max_ms: float = 75.0
    noise_window_samples: int = 3  # moving median; 1 turns noise reduction off
    velocity_window_ms: float = 20.0
    velocity_threshold_degps: float = 30.0
    merge_max_gap_ms: float = 75.0
    merge_max_angle_deg: float = 0.5
    discard_min_duration_ms: float = 60.0
    sample_rate_hz: float = 90.0  # the tracker's nominal rate (4C: 90 Hz); sets samples per window

    def __post_init__(self) -> None:
        if self.noise_window_samples < 1 or self.noise_window_samples % 2 == 0:
            raise ValueError("noise_window_samples must be a positive odd number")
        if self.sample_rate_hz <= 0:
            raise ValueError("sample_rate_hz must be positive")

    @property
    def velocity_half_window_samples(self) -> int:
        """Samples each side of the centre sample spanned by the velocity window (at least 1:
        on a 90 Hz tracker a 20 ms window holds only 2-3 samples)."""
        return max(1, round(self.velocity_window_ms * 1e-3 * self.sample_rate_hz / 2.0))

    @property
    def settle_s(self) -> float:
        """How far behind the newest sample a sample's class is final: a gap may still be filled
        up to ``gap_fill_max_ms`` later, and the median and velocity windows look ahead."""
        ahead = self.noise_window_samples // 2 + self.velocity_half_window_samples + 1
        return self.gap_fill_max_ms * 1e-3 + ahead / self.sample_rate_hz


class SampleClass:
    """Per-sample labels of step 5."""

    UNKNOWN = 0
    FIXATION = 1
    SACCADE = 2


@dataclass(frozen=True, slots=True)
class AttentionalPoint:
    """A fixation centroid with its weight: the fixation's duration (``weight_s``, seconds) and
    that duration's share of all fixation time (``share``, 0..1)."""

    t_s: float
    x: float
    y: float
    weight_s: float
    share: float


def angle_between_deg(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, geometry: DisplayGeometry
) -> np.ndarray:
    """Visual angle (deg) between gaze points on the display (``DisplayGeometry.angle_between_deg``)."""
    return geometry.angle_between_deg(x0, y0, x1, y1)


_FIELDS = operator.attrgetter("t_s", "x", "y", "valid")  # a GazeSample's (t_s, x, y, valid)


def _as_arrays(samples: Sequence[GazeSample]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = len(samples)
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)
    # one pass over the samples (not one per field): columns of a (4, n) float64 array, filled from a
    # flat stream of the fields (a list of tuples costs numpy a sequence each)
    flat = np.fromiter(itertools.chain.from_iterable(map(_FIELDS, samples)), np.float64, 4 * n)
    a = flat.reshape(n, 4).T.copy()
    return a[0], a[1], a[2], a[3] != 0.0


def _gap_fill(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray, max_gap_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: linear interpolation across holes of at most ``max_gap_s`` (time from the last
    valid sample before the hole to the first valid one after it)."""
    x = x.copy()
    y = y.copy()
    filled = valid.copy()
    idx = np.flatnonzero(valid)
    holes = np.flatnonzero(np.diff(idx) >= 2)  # valid sample idx[k] is followed by a hole
    for k in holes.tolist():
        a, b = int(idx[k]), int(idx[k + 1])
        if not (0.0 < t[b] - t[a] <= max_gap_s + 1e-9):
            continue
        w = (t[a + 1 : b] - t[a]) / (t[b] - t[a])
        x[a + 1 : b] = x[a] + w * (x[b] - x[a])
        y[a + 1 : b] = y[a] + w * (y[b] - y[a])
        filled[a + 1 : b] = True
    return x, y, filled


def _moving_median(v: np.ndarray, window: int) -> np.ndarray:
    """Step 3: centred moving median over the valid samples of the window (edges use what there
    is); invalid samples stay invalid."""
    if window == 1 or len(v) == 0:
        return v.copy()
    if window == 3:
        return _median_of_three(v)
    return _window_median(v, window)


def _window_median(v: np.ndarray, window: int) -> np.ndarray:
    """``_moving_median`` of any odd window, by sorting each window."""
    h = window // 2
    padded = np.concatenate([np.full(h, np.nan), v, np.full(h, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, window)
    out = np.full_like(v, np.nan)
    ok = np.isfinite(v)
    if ok.any():
        srt = np.sort(windows[ok], axis=1)  # nan sorts last
        k = np.isfinite(srt).sum(axis=1)  # valid samples per window, at least the centre one
        rows = np.arange(len(srt))
        out[ok] = 0.5 * (srt[rows, (k - 1) // 2] + srt[rows, k // 2])  # median of the valid ones
    return out


def _median_of_three(v: np.ndarray) -> np.ndarray:
    """``_moving_median`` for the default window of 3, without sorting windows: the median of three
    valid samples, the mean of two, the centre alone; the same values (0.5 (s + s) is s exactly)."""
    nan = np.array([np.nan])
    prev = np.concatenate([nan, v[:-1]])
    nxt = np.concatenate([v[1:], nan])
    fp, fn = np.isfinite(prev), np.isfinite(nxt)
    med = np.maximum(np.minimum(prev, v), np.minimum(np.maximum(prev, v), nxt))
    two = 0.5 * (v + np.where(fp, prev, nxt))
    out = np.where(fp & fn, med, np.where(fp | fn, two, v))
    out[~np.isfinite(v)] = np.nan
    return out


def _velocity_degps(t: np.ndarray, x: np.ndarray, y: np.ndarray, h: int, geometry: DisplayGeometry) -> np.ndarray:
    """Step 4: angular velocity between the first and last valid samples of the window
    ``[i - h, i + h]`` (clipped at the ends) divided by their time difference; nan when the
    window holds fewer than two valid samples or the centre sample is invalid."""
    n = len(t)
    vel = np.full(n, np.nan)
    if n < 2:
        return vel
    ok = np.isfinite(x)
    pos = np.arange(n)
    # first valid index at or after k, and last valid index at or before k
    nxt = np.where(ok, pos, n)
    nxt = np.minimum.accumulate(nxt[::-1])[::-1]
    prv = np.where(ok, pos, -1)
    prv = np.maximum.accumulate(prv)
    lo = nxt[np.clip(pos - h, 0, n - 1)]
    hi = prv[np.clip(pos + h, 0, n - 1)]
    use = ok & (lo < n) & (hi >= 0) & (hi > lo)
    a = lo[use]
    b = hi[use]
    dt = t[b] - t[a]
    ang = angle_between_deg(x[a], y[a], x[b], y[b], geometry)
    with np.errstate(divide="ignore", invalid="ignore"):
        vel[use] = np.where(dt > 0, ang / dt, np.nan)
    return vel


def classify_samples(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray, config: IVTConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps 1-5 over arrays of sample times (s), normalised positions and validity.

    Returns ``(labels, x_filled, y_filled, velocity_degps)``: ``labels`` holds ``SampleClass``
    values; the gap-filled (not median-filtered) positions are what fixation centroids average.
    With the median window of 1 or 3 samples (the default) one numba kernel runs the steps
    (``_gaze_kernels.classify``, the same arithmetic as ``_classify_numpy``).
    """
    if config.noise_window_samples > 3:
        return _classify_numpy(t, x, y, valid, config)
    return _classify_kernel(
        np.ascontiguousarray(t, dtype=np.float64),
        np.ascontiguousarray(x, dtype=np.float64),
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(valid, dtype=np.bool_),
        _KernelArgs(config),
    )


class _KernelArgs:
    """The kernel's constant arguments of one ``IVTConfig`` (an ``IVTFilter`` builds them once, not
    per batch)."""

    __slots__ = ("geo", "h", "max_gap_s", "threshold", "window")

    def __init__(self, config: IVTConfig) -> None:
        g = config.geometry
        self.max_gap_s = config.gap_fill_max_ms * 1e-3
        self.window = config.noise_window_samples
        self.h = config.velocity_half_window_samples
        self.geo = np.array([g.width_mm, g.height_mm, g.viewing_distance_mm], dtype=np.float64)
        self.threshold = float(config.velocity_threshold_degps)


def _classify_kernel(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray, k: _KernelArgs
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``classify_samples``' kernel path on contiguous float64 ``t``, ``x``, ``y`` and bool ``valid``."""
    n = t.shape[0]
    labels = np.empty(n, dtype=np.int8)
    xf, yf, vel = np.empty(n), np.empty(n), np.empty(n)
    _gk.classify(t, x, y, valid, k.max_gap_s, k.window, k.h, k.geo, k.threshold, labels, xf, yf, vel)
    return labels, xf, yf, vel


def _classify_numpy(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray, config: IVTConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``classify_samples`` in numpy, step by step (any median window; the kernel's reference)."""
    valid = np.asarray(valid, dtype=bool) & np.isfinite(x) & np.isfinite(y) & np.isfinite(t)
    x = np.where(valid, x, np.nan)
    y = np.where(valid, y, np.nan)
    xf, yf, filled = _gap_fill(t, x, y, valid, config.gap_fill_max_ms * 1e-3)  # step 1
    xs = _moving_median(xf, config.noise_window_samples)  # step 3
    ys = _moving_median(yf, config.noise_window_samples)
    vel = _velocity_degps(t, xs, ys, config.velocity_half_window_samples, config.geometry)  # 4
    labels = np.full(len(t), SampleClass.UNKNOWN, dtype=np.int8)  # step 5
    known = np.isfinite(vel) & filled
    labels[known & (vel < config.velocity_threshold_degps)] = SampleClass.FIXATION
    labels[known & (vel >= config.velocity_threshold_degps)] = SampleClass.SACCADE
    return labels, xf, yf, vel


@dataclass(slots=True)
class _Run:
    """A fixation being built: sums for the centroid."""

    start_s: float
    end_s: float
    sum_x: float
    sum_y: float
    n: int

    @property
    def cx(self) -> float:
        return self.sum_x / self.n

    @property
    def cy(self) -> float:
        return self.sum_y / self.n

    def absorb(self, other: _Run) -> None:
        self.end_s = other.end_s
        self.sum_x += other.sum_x
        self.sum_y += other.sum_y
        self.n += other.n

    def to_fixation(self) -> Fixation:
        return Fixation(self.start_s, self.end_s, self.cx, self.cy, self.n)


class _Grouper:
    """Steps 6 and 7 as a left-to-right state machine over labelled samples, so the batch and the
    incremental filter share it. Feed settled samples with ``feed``; ``flush`` at the end."""

    def __init__(self, config: IVTConfig) -> None:
        self.config = config
        self._open: _Run | None = None  # the fixation run the current samples extend
        self._pending: _Run | None = None  # the last closed run, waiting for a merge decision

    def feed(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, labels: np.ndarray) -> list[Fixation]:
        out: list[Fixation] = []
        fixation = int(SampleClass.FIXATION)
        merge_gap_s = self.config.merge_max_gap_ms * 1e-3  # (the same product as per sample before)
        for ti, xi, yi, li in zip(t.tolist(), x.tolist(), y.tolist(), labels.tolist()):
            if li == fixation:
                if self._open is None:
                    self._open = _Run(ti, ti, xi, yi, 1)
                else:
                    self._open.end_s = ti
                    self._open.sum_x += xi
                    self._open.sum_y += yi
                    self._open.n += 1
            elif self._open is not None:
                self._close_open(out)
            # no fixation can start within the merge gap any more: the pending one is final
            if self._pending is not None and self._open is None and ti - self._pending.end_s > merge_gap_s:
                self._emit(self._pending, out)
                self._pending = None
        return out

    def _close_open(self, out: list[Fixation]) -> None:
        run, self._open = self._open, None
        assert run is not None
        p = self._pending
        if p is not None:
            gap_s = run.start_s - p.end_s
            angle = float(
                angle_between_deg(
                    np.asarray(p.cx, dtype=np.float64),
                    np.asarray(p.cy, dtype=np.float64),
                    np.asarray(run.cx, dtype=np.float64),
                    np.asarray(run.cy, dtype=np.float64),
                    self.config.geometry,
                )
            )
            if gap_s <= self.config.merge_max_gap_ms * 1e-3 + 1e-9 and angle <= self.config.merge_max_angle_deg:
                p.absorb(run)  # step 6: merge
                return
            self._emit(p, out)
        self._pending = run

    def _emit(self, run: _Run, out: list[Fixation]) -> None:
        if run.end_s - run.start_s + 1e-9 >= self.config.discard_min_duration_ms * 1e-3:  # step 7
            out.append(run.to_fixation())

    def flush(self) -> list[Fixation]:
        out: list[Fixation] = []
        if self._open is not None:
            self._close_open(out)
        if self._pending is not None:
            self._emit(self._pending, out)
            self._pending = None
        return out


def ivt_fixations(samples: Sequence[GazeSample], config: IVTConfig | None = None) -> list[Fixation]:
    """The Tobii I-VT fixation filter over a recording (samples oldest first)."""
    config = config or IVTConfig()
    if not samples:
        return []
    t, x, y, valid = _as_arrays(samples)
    labels, xf, yf, _ = classify_samples(t, x, y, valid, config)
    grouper = _Grouper(config)
    return grouper.feed(t, xf, yf, labels) + grouper.flush()


class IVTFilter:
    """The I-VT filter for live use: ``push(samples)`` returns the fixations that became final.

    A sample's class is final ``config.settle_s`` after it (gap fill and the look-ahead of the
    median and velocity windows); a fixation is final once no later fixation can merge with it.
    ``flush()`` ends the stream. The fixations so far are in ``fixations``.
    """

    def __init__(self, config: IVTConfig | None = None) -> None:
        self.config = config or IVTConfig()
        self._grouper = _Grouper(self.config)
        # the samples not yet dropped, as arrays (t, x, y, valid): converted once, when pushed
        self._buf: tuple[np.ndarray, ...] = _as_arrays([])
        self._n_settled = 0  # samples at the head of _buf already fed to the grouper
        self.fixations: list[Fixation] = []
        self.samples_seen = 0
        # the config's derived constants, once (it is frozen): the kernel's arguments (None: the numpy
        # path of a wider median window) and the settle time
        self._kernel = _KernelArgs(self.config) if self.config.noise_window_samples <= 3 else None
        self._settle_s = self.config.settle_s

    def push(self, samples: Iterable[GazeSample]) -> list[Fixation]:
        new = list(samples)
        self.samples_seen += len(new)
        if new:
            (bt, bx, by, bv), (nt, nx, ny, nv) = self._buf, _as_arrays(new)
            self._buf = (np.concatenate([bt, nt]), np.concatenate([bx, nx]), np.concatenate([by, ny]),
                         np.concatenate([bv, nv]))  # fmt: skip
        if not len(self._buf[0]):
            return []
        out = self._settle(float(self._buf[0][-1]) - self._settle_s)
        self.fixations.extend(out)
        return out

    def flush(self) -> list[Fixation]:
        out = self._settle(None) if len(self._buf[0]) else []
        out += self._grouper.flush()
        self.fixations.extend(out)
        return out

    def _settle(self, settled_until_s: float | None) -> list[Fixation]:
        """Feed the grouper the samples from the first unsettled one up to (not including) the
        first later one not stamped at or before ``settled_until_s`` (None: every sample)."""
        t, x, y, valid = self._buf  # (contiguous float64 and bool: _as_arrays' and their concatenations)
        k = self._kernel
        labels, xf, yf, _ = (
            classify_samples(t, x, y, valid, self.config) if k is None else _classify_kernel(t, x, y, valid, k)
        )
        end = len(t)
        if settled_until_s is not None:  # one array pass, not a Python call per sample
            late = np.flatnonzero(~(t[self._n_settled :] <= settled_until_s))  # (a NaN stamp is late)
            if late.size:
                end = self._n_settled + int(late[0])
        out = self._grouper.feed(
            t[self._n_settled : end],
            xf[self._n_settled : end],
            yf[self._n_settled : end],
            labels[self._n_settled : end],
        )
        self._n_settled = end
        # keep enough settled history for the windows of the samples still to settle
        keep_s = 2.0 * self._settle_s
        drop = 0
        if self._n_settled:
            kept = np.flatnonzero(~(t[: self._n_settled] < t[self._n_settled - 1] - keep_s))
            drop = int(kept[0]) if kept.size else self._n_settled
        if drop:
            self._buf = (t[drop:], x[drop:], y[drop:], valid[drop:])
            self._n_settled -= drop
        return out

    def heatmap(self, rows: int = 9, cols: int = 16) -> np.ndarray:
        """Dwell heat map of the fixations so far (``dwell_heatmap``)."""
        return dwell_heatmap(self.fixations, rows, cols)


def attentional_points(fixations: Sequence[Fixation]) -> list[AttentionalPoint]:
    """Attentional points: fixation centroids weighted by fixation duration."""
    total_s = sum(f.duration_s for f in fixations)
    return [
        AttentionalPoint(
            t_s=f.start_s,
            x=f.x,
            y=f.y,
            weight_s=f.duration_s,
            share=(f.duration_s / total_s) if total_s > 0 else 0.0,
        )
        for f in fixations
    ]


def attention_centroid(fixations: Sequence[Fixation]) -> tuple[float, float] | None:
    """The duration-weighted mean of the fixation centroids, or None without fixation time."""
    w = np.array([f.duration_s for f in fixations], dtype=np.float64)
    if len(w) == 0 or w.sum() <= 0:
        return None
    x = np.array([f.x for f in fixations])
    y = np.array([f.y for f in fixations])
    return float((w * x).sum() / w.sum()), float((w * y).sum() / w.sum())


def dwell_heatmap(fixations: Sequence[Fixation], rows: int = 9, cols: int = 16) -> np.ndarray:
    """Seconds of fixation whose centroid falls in each cell of a ``rows`` x ``cols`` grid over
    the display (row 0 at the top, column 0 at the left). Centroids off the display are left out.
    """
    grid = np.zeros((rows, cols), dtype=np.float64)
    for f in fixations:
        if not (0.0 <= f.x < 1.0 and 0.0 <= f.y < 1.0):
            continue
        grid[int(f.y * rows), int(f.x * cols)] += f.duration_s
    return grid
