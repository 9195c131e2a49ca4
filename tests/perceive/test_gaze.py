"""The I-VT fixation filter against synthetic gaze whose fixations and saccades are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pacavatar.msgs import GazeSample
from pacavatar.perceive.gaze import (
    DisplayGeometry,
    Fixation,
    IVTConfig,
    IVTFilter,
    SampleClass,
    angle_between_deg,
    attention_centroid,
    attentional_points,
    classify_samples,
    dwell_heatmap,
    ivt_fixations,
)

RATE_HZ = 90.0
DT = 1.0 / RATE_HZ
GEO = DisplayGeometry()


def norm_per_deg_x() -> float:
    """Normalised x units per degree near the display centre."""
    return GEO.viewing_distance_mm * math.tan(math.radians(1.0)) / GEO.width_mm


def synth(segments, t0: float = 0.0, start=(0.5, 0.5), noise_deg: float = 0.0, seed: int = 0):
    """Samples at 90 Hz from segments: ("fix", dur_ms), ("sac", x, y, dur_ms) linear move,
    ("gap", dur_ms) invalid samples. Returns the samples."""
    rng = np.random.default_rng(seed)
    out: list[GazeSample] = []
    x, y = start
    t = t0
    sd = noise_deg * norm_per_deg_x()
    for seg in segments:
        kind = seg[0]
        if kind == "fix":
            n = round(seg[1] * 1e-3 * RATE_HZ)
            for _ in range(n):
                out.append(GazeSample(t, x + rng.normal(0, sd), y + rng.normal(0, sd), True))
                t += DT
        elif kind == "sac":
            x1, y1, dur = seg[1], seg[2], seg[3]
            n = max(1, round(dur * 1e-3 * RATE_HZ))
            for k in range(1, n + 1):
                w = k / n
                out.append(GazeSample(t, x + w * (x1 - x), y + w * (y1 - y), True))
                t += DT
            x, y = x1, y1
        elif kind == "gap":
            n = round(seg[1] * 1e-3 * RATE_HZ)
            for _ in range(n):
                out.append(GazeSample(t, float("nan"), float("nan"), False))
                t += DT
        else:
            raise ValueError(kind)
    return out


def test_angle_between_matches_geometry():
    # a point 100 mm right of the centre, seen from 600 mm: atan(100/600)
    dx = 100.0 / GEO.width_mm
    a = angle_between_deg(np.float64(0.5), np.float64(0.5), np.float64(0.5 + dx), np.float64(0.5), GEO)
    assert float(a) == pytest.approx(math.degrees(math.atan(100.0 / 600.0)), rel=1e-9)
    # symmetric and zero on itself
    assert float(angle_between_deg(np.float64(0.2), np.float64(0.3), np.float64(0.2), np.float64(0.3), GEO)) == 0.0


def test_two_fixations_and_a_saccade():
    samples = synth([("fix", 300), ("sac", 0.8, 0.3, 40), ("fix", 250)], noise_deg=0.05)
    fx = ivt_fixations(samples)
    assert len(fx) == 2
    a, b = fx
    assert (a.x, a.y) == pytest.approx((0.5, 0.5), abs=0.01)
    assert (b.x, b.y) == pytest.approx((0.8, 0.3), abs=0.01)
    assert a.start_s == pytest.approx(0.0, abs=2 * DT)
    # 27 fixation samples (0 .. 26 DT), 4 saccade samples, then 22 fixation samples
    assert a.end_s == pytest.approx(26 * DT, abs=2 * DT)
    assert b.start_s == pytest.approx(31 * DT, abs=2 * DT)
    assert b.end_s == pytest.approx(52 * DT, abs=1e-9)
    assert a.duration_s > 0.25 and b.duration_s > 0.2


def _pursuit(speed_degps: float, dur_ms: float):
    """A smooth horizontal movement at ``speed_degps`` (small angles near the centre)."""
    dx = speed_degps * dur_ms * 1e-3 * norm_per_deg_x()
    return synth([("sac", 0.5 + dx, 0.5, dur_ms)], start=(0.5, 0.5))


def test_velocity_threshold_separates_slow_from_fast():
    slow = _pursuit(20.0, 500)
    fast = _pursuit(45.0, 500)
    assert len(ivt_fixations(slow)) == 1
    assert ivt_fixations(fast) == []
    # the same fast movement counts as fixation once the threshold is above it
    assert len(ivt_fixations(fast, IVTConfig(velocity_threshold_degps=60.0))) == 1


def test_velocity_is_in_degrees_per_second():
    samples = _pursuit(25.0, 400)
    t = np.array([s.t_s for s in samples])
    x = np.array([s.x for s in samples])
    y = np.array([s.y for s in samples])
    _, _, _, vel = classify_samples(t, x, y, np.ones(len(t), bool), IVTConfig())
    assert np.nanmedian(vel) == pytest.approx(25.0, rel=0.03)


def test_gap_fill_bridges_short_holes_only():
    short = synth([("fix", 200), ("gap", 50), ("fix", 200)])
    fx = ivt_fixations(short)
    assert len(fx) == 1
    n_total = len(short)
    assert fx[0].n_samples >= n_total - 2  # the hole's samples were filled and counted
    # without gap fill, merging still joins the halves (same place, hole < 75 ms) with fewer samples
    fx_nofill = ivt_fixations(short, IVTConfig(gap_fill_max_ms=0.0))
    assert len(fx_nofill) == 1
    assert fx_nofill[0].n_samples < fx[0].n_samples - 3
    # a 150 ms hole (a blink) is neither filled nor merged
    long = synth([("fix", 200), ("gap", 150), ("fix", 200)])
    assert len(ivt_fixations(long)) == 2


def test_merge_adjacent_fixations():
    # a 50 ms loss of tracking (not filled) splits one fixation; the halves are 0.3 deg apart
    d = 0.3 * norm_per_deg_x()
    nofill = IVTConfig(gap_fill_max_ms=0.0)
    samples = synth([("fix", 200), ("gap", 50), ("sac", 0.5 + d, 0.5, 11), ("fix", 200)])
    assert len(ivt_fixations(samples, nofill)) == 1
    assert len(ivt_fixations(samples, IVTConfig(gap_fill_max_ms=0.0, merge_max_angle_deg=0.2))) == 2
    assert len(ivt_fixations(samples, IVTConfig(gap_fill_max_ms=0.0, merge_max_gap_ms=40.0))) == 2
    # 2 deg apart: a real move, never merged
    far = 2.0 * norm_per_deg_x()
    samples = synth([("fix", 200), ("gap", 50), ("sac", 0.5 + far, 0.5, 11), ("fix", 200)])
    assert len(ivt_fixations(samples, nofill)) == 2


def test_merge_across_a_noise_excursion():
    # three fast samples out and back (no turning point with zero velocity), then 0.3 deg away
    d = 0.3 * norm_per_deg_x()
    samples = synth([("fix", 200), ("sac", 0.6, 0.5, 22), ("sac", 0.5 + d, 0.5, 11), ("fix", 200)])
    labels, *_ = classify_samples(
        np.array([s.t_s for s in samples]),
        np.array([s.x for s in samples]),
        np.array([s.y for s in samples]),
        np.ones(len(samples), bool),
        IVTConfig(),
    )
    assert (labels == SampleClass.SACCADE).sum() >= 3
    assert len(ivt_fixations(samples)) == 1
    assert len(ivt_fixations(samples, IVTConfig(merge_max_angle_deg=0.0))) == 2


def test_discard_short_fixations():
    far = 0.2
    samples = synth([("fix", 200), ("sac", 0.5 + far, 0.5, 33), ("fix", 40), ("sac", 0.5, 0.5, 33), ("fix", 200)])
    fx = ivt_fixations(samples)
    assert len(fx) == 2
    assert all(f.x < 0.55 for f in fx)
    kept = ivt_fixations(samples, IVTConfig(discard_min_duration_ms=0.0))
    assert len(kept) == 3
    assert kept[1].x == pytest.approx(0.5 + far, abs=0.01)
    assert kept[1].duration_s < 0.06


def test_attentional_points_and_heatmap():
    fx = [
        Fixation(0.0, 0.3, 0.1, 0.1, 27),
        Fixation(0.4, 0.5, 0.9, 0.9, 9),
        Fixation(0.6, 1.2, 1.5, 0.5, 54),  # off the display
    ]
    pts = attentional_points(fx)
    assert [p.weight_s for p in pts] == pytest.approx([0.3, 0.1, 0.6])
    assert sum(p.share for p in pts) == pytest.approx(1.0)
    cx, cy = attention_centroid(fx)
    assert cx == pytest.approx((0.1 * 0.3 + 0.9 * 0.1 + 1.5 * 0.6) / 1.0)
    assert cy == pytest.approx((0.1 * 0.3 + 0.9 * 0.1 + 0.5 * 0.6) / 1.0)
    grid = dwell_heatmap(fx, rows=4, cols=4)
    assert grid[0, 0] == pytest.approx(0.3)
    assert grid[3, 3] == pytest.approx(0.1)
    assert grid.sum() == pytest.approx(0.4)  # the off-display fixation is left out
    assert attention_centroid([]) is None


def _recording(seed: int) -> list[GazeSample]:
    rng = np.random.default_rng(seed)
    segs = []
    for _ in range(12):
        segs.append(("fix", float(rng.uniform(40, 400))))
        if rng.random() < 0.3:
            segs.append(("gap", float(rng.uniform(20, 200))))
        segs.append(("sac", float(rng.uniform(0.05, 0.95)), float(rng.uniform(0.05, 0.95)), 33))
    return synth(segs, t0=10.0, noise_deg=0.1, seed=seed)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), chunks=st.lists(st.integers(1, 40), min_size=1, max_size=20))
def test_incremental_equals_batch(seed, chunks):
    samples = _recording(seed)
    batch = ivt_fixations(samples)
    f = IVTFilter()
    got: list[Fixation] = []
    i = 0
    k = 0
    while i < len(samples):
        n = chunks[k % len(chunks)]
        got += f.push(samples[i : i + n])
        i += n
        k += 1
    got += f.flush()
    assert got == batch
    assert f.fixations == batch


def test_incremental_emits_while_streaming_not_only_at_flush():
    samples = _recording(3)
    f = IVTFilter()
    live = []
    for s in samples:
        live += f.push([s])
    batch = ivt_fixations(samples)
    # a fixation waits only while a later one could still merge with it: at the end of the
    # stream at most the last closed fixation and the open one are held back
    assert len(live) >= len(batch) - 2
    assert live == batch[: len(live)]


finite_or_not = st.one_of(st.floats(-5, 5), st.just(float("nan")), st.just(float("inf")))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 0.05), finite_or_not, finite_or_not, st.booleans()), max_size=200))
def test_any_input_gives_fixations_or_nothing(rows):
    t = 0.0
    samples = []
    for dt, x, y, v in rows:
        t += dt
        samples.append(GazeSample(t, x, y, v))
    fx = ivt_fixations(samples)
    for f in fx:
        assert math.isfinite(f.x) and math.isfinite(f.y)
        assert f.end_s >= f.start_s
    f = IVTFilter()
    assert f.push(samples) + f.flush() == fx


def test_labels_mark_invalid_as_unknown():
    samples = synth([("fix", 100), ("gap", 200), ("fix", 100)])
    t = np.array([s.t_s for s in samples])
    x = np.array([s.x for s in samples])
    y = np.array([s.y for s in samples])
    v = np.array([s.valid for s in samples])
    labels, *_ = classify_samples(t, x, y, v, IVTConfig())
    assert (labels[~v] == SampleClass.UNKNOWN).all()
    assert (labels[v] == SampleClass.FIXATION).all()


def test_config_rejects_even_median_window():
    with pytest.raises(ValueError):
        IVTConfig(noise_window_samples=4)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.one_of(st.floats(-2, 2), st.just(float("nan"))), min_size=1, max_size=60),
    st.sampled_from([1, 3, 5, 7]),
)
def test_moving_median_matches_numpy_nanmedian(values, window):
    from pacavatar.perceive.gaze import _moving_median

    v = np.array(values)
    got = _moving_median(v, window)
    h = window // 2
    for i in range(len(v)):
        if math.isnan(v[i]):
            assert math.isnan(got[i])
        else:
            ref = np.nanmedian(v[max(0, i - h) : i + h + 1])
            assert got[i] == pytest.approx(ref, abs=1e-12)


def test_the_median_of_three_is_the_sorted_windows_median() -> None:
    """The default 3-sample noise filter (closed form) gives exactly the sorted-window median,
    with invalid neighbours, ties and runs of gaps."""
    from pacavatar.perceive.gaze import _median_of_three, _window_median

    rng = np.random.default_rng(0)
    for _ in range(500):
        n = int(rng.integers(1, 30))
        v = rng.normal(size=n)
        v[rng.random(n) < rng.random()] = np.nan
        if rng.random() < 0.3:
            v = np.round(v, 1)
        assert np.array_equal(_median_of_three(v), _window_median(v, 3), equal_nan=True)


@pytest.mark.parametrize("window", [1, 3])
def test_the_kernel_classifies_as_the_numpy_steps_bit_for_bit(window) -> None:
    """``classify_samples`` (one numba kernel for median windows of 1 and 3) gives exactly the
    labels, gap-filled positions and velocities of the numpy steps, on streams with fixations,
    saccades, invalid and non-finite samples, short and long holes, a repeated stamp and a stream
    of one sample."""
    from pacavatar.perceive.gaze import _classify_numpy

    cfg = IVTConfig(noise_window_samples=window)
    rng = np.random.default_rng(1)
    seen = np.zeros(3, dtype=int)  # labels met, per SampleClass
    for trial in range(300):
        n = int(rng.integers(1, 90))
        t = np.cumsum(rng.choice([DT, DT, DT, 0.0, 3 * DT, 0.1], size=n))
        steps = rng.choice([0.0, 0.0, 0.0, 0.05], size=(n, 2)) + rng.normal(scale=2e-4, size=(n, 2))
        xy = 0.5 + np.cumsum(steps, axis=0)
        if trial % 3 == 0:
            xy = np.round(xy, 2)  # ties in the medians
        valid = rng.random(n) > rng.random() * 0.5
        xy[rng.random(n) < 0.05] = np.nan
        if trial % 7 == 0 and n > 2:
            t[n // 2] = np.nan
        got = classify_samples(t, xy[:, 0], xy[:, 1], valid, cfg)
        ref = _classify_numpy(t, xy[:, 0], xy[:, 1], valid, cfg)
        for a, b in zip(got, ref, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), trial
        seen += np.bincount(got[0], minlength=3)
    assert (seen > 100).all()  # the streams held fixation, saccade and unknown samples
