"""Numba kernel of the I-VT filter's steps 1-5 (``gaze.classify_samples``), for the default median
window of 1 or 3 samples.

The same arithmetic in the same order as the numpy steps of ``gaze.py`` (``_gap_fill``,
``_median_of_three``, ``_velocity_degps``, ``DisplayGeometry.angle_between_deg``), one loop per
step: a live gaze stream is classified in batches of about 0.5 s (70 samples with the history the
windows need), where the numpy version's ~100 small-array operations cost ~0.25 ms a batch and
this one a few microseconds. ``tests/perceive/test_gaze.py`` requires equal outputs, bit for bit.
"""

# mypy: allow-untyped-defs
# (numba compiles each kernel for the argument types of its first call and ignores annotations;
# the typed interface mypy checks is gaze.py's classify_samples.)

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def classify(t, x_in, y_in, valid_in, max_gap_s, window, h, geo, threshold, labels, xf, yf, vel):  # pragma: no cover
    """Steps 1-5 into ``labels`` (int8 ``SampleClass``), ``xf``/``yf`` (gap-filled positions, NaN
    where neither valid nor filled) and ``vel`` (deg/s, NaN where unknown). ``window``: the moving
    median's 1 or 3 samples; ``h``: velocity half window (samples); ``geo`` = display width,
    height and viewing distance (mm)."""
    n = t.shape[0]
    nan = np.nan
    valid = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        ok = valid_in[i] and math.isfinite(x_in[i]) and math.isfinite(y_in[i]) and math.isfinite(t[i])
        valid[i] = ok
        xf[i] = x_in[i] if ok else nan
        yf[i] = y_in[i] if ok else nan
    # step 1: linear interpolation across holes of at most max_gap_s between valid samples
    filled = valid.copy()
    a = -1
    for b in range(n):
        if not valid[b]:
            continue
        if a >= 0 and b - a >= 2:
            span = t[b] - t[a]
            if 0.0 < span <= max_gap_s + 1e-9:
                dx = xf[b] - xf[a]
                dy = yf[b] - yf[a]
                for i in range(a + 1, b):
                    w = (t[i] - t[a]) / span
                    xf[i] = xf[a] + w * dx
                    yf[i] = yf[a] + w * dy
                    filled[i] = True
        a = b
    # step 3: moving median of 3 over the valid samples of each window (1: none)
    xs = np.empty(n)
    ys = np.empty(n)
    for c in range(2):
        v = xf if c == 0 else yf
        s = xs if c == 0 else ys
        for i in range(n):
            vi = v[i]
            if not math.isfinite(vi):
                s[i] = nan
                continue
            if window == 1:
                s[i] = vi
                continue
            p = v[i - 1] if i > 0 else nan
            q = v[i + 1] if i < n - 1 else nan
            fp = math.isfinite(p)
            fq = math.isfinite(q)
            if fp and fq:
                s[i] = max(min(p, vi), min(max(p, vi), q))
            elif fp:
                s[i] = 0.5 * (vi + p)
            elif fq:
                s[i] = 0.5 * (vi + q)
            else:
                s[i] = vi
    # step 4: angular velocity between the first and last valid samples of [i - h, i + h]
    nxt = np.empty(n, dtype=np.int64)  # first valid index at or after k (n: none)
    prv = np.empty(n, dtype=np.int64)  # last valid index at or before k (-1: none)
    m = n
    for k in range(n - 1, -1, -1):
        if math.isfinite(xs[k]):
            m = k
        nxt[k] = m
    m = -1
    for k in range(n):
        if math.isfinite(xs[k]):
            m = k
        prv[k] = m
    wmm, hmm, d = geo[0], geo[1], geo[2]
    deg = 180.0 / math.pi
    for i in range(n):
        vel[i] = nan
        if n < 2 or not math.isfinite(xs[i]):
            continue
        lo = nxt[min(max(i - h, 0), n - 1)]
        hi = prv[min(max(i + h, 0), n - 1)]
        if lo >= n or hi < 0 or hi <= lo:
            continue
        dt = t[hi] - t[lo]
        ax = (xs[lo] - 0.5) * wmm
        ay = (ys[lo] - 0.5) * hmm
        bx = (xs[hi] - 0.5) * wmm
        by = (ys[hi] - 0.5) * hmm
        cx = ay * d - d * by
        cy = d * bx - ax * d
        cz = ax * by - ay * bx
        cross = math.sqrt(cx * cx + cy * cy + cz * cz)
        dot = ax * bx + ay * by + d * d
        ang = math.atan2(cross, dot) * deg
        if dt > 0:
            vel[i] = ang / dt
    # step 5: the I-VT classifier
    for i in range(n):
        vi = vel[i]
        if math.isfinite(vi) and filled[i]:
            labels[i] = 1 if vi < threshold else 2  # SampleClass.FIXATION, SACCADE
        else:
            labels[i] = 0  # SampleClass.UNKNOWN
