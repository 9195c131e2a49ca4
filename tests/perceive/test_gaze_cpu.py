"""The gaze filter's CPU cuts against the paths they replaced: the samples' arrays from a flat
stream of fields are those of the list of tuples; a filter with its constants built once classifies
as ``classify_samples`` does: the same fixations as the batch filter."""

from __future__ import annotations

import numpy as np

from pacavatar.msgs import GazeSample
from pacavatar.perceive.gaze import IVTConfig, IVTFilter, _as_arrays, ivt_fixations


def test_the_sample_arrays_are_the_list_of_tuples_ones() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 2, 45, 300):
        ss = [
            GazeSample(float(t), float(x), float(y), bool(v) if k % 3 else np.bool_(v))
            for k, (t, x, y, v) in enumerate(
                zip(np.cumsum(rng.uniform(0.005, 0.02, n)), rng.random(n), rng.random(n), rng.random(n) > 0.2)
            )  # fmt: skip
        ]
        ss[0] = GazeSample(ss[0].t_s, float("nan"), ss[0].y, True)
        t, x, y, valid = _as_arrays(ss)
        ref = np.array([(s.t_s, s.x, s.y, s.valid) for s in ss], dtype=np.float64).T.copy()
        for got, want in zip((t, x, y), ref[:3]):
            assert got.dtype == np.float64 and got.flags.c_contiguous
            assert np.array_equal(got, want, equal_nan=True)
        assert valid.dtype == np.bool_ and np.array_equal(valid, ref[3] != 0.0)
    assert all(a.size == 0 for a in _as_arrays([]))


def test_the_live_filter_classifies_each_batch_as_classify_samples() -> None:
    rng = np.random.default_rng(1)
    n = 900
    t = np.arange(n) / 90.0
    # fixations at a few spots with saccades between, a few dropouts
    spots = rng.random((12, 2))
    seg = np.minimum(np.arange(n) // 75, 11)
    x = spots[seg, 0] + rng.normal(0.0, 0.002, n)
    y = spots[seg, 1] + rng.normal(0.0, 0.002, n)
    valid = rng.random(n) > 0.05
    ss = [GazeSample(float(a), float(b), float(c), bool(d)) for a, b, c, d in zip(t, x, y, valid)]
    for cfg in (IVTConfig(), IVTConfig(noise_window_samples=5)):
        f = IVTFilter(cfg)  # (its kernel's constants built once; the batch filter builds them per call)
        seen = []
        for k in range(0, n, 45):
            seen += f.push(ss[k : k + 45])
        seen += f.flush()
        assert seen == ivt_fixations(ss, cfg) and len(seen) >= 8
