"""CogEstimator.estimate (one fused function) gives the same bits as the chain it replaced:
``raw_cog`` -> ``OperatorCalibration.normalise`` -> ``apply_dead_zone``, as it was at 3c207df."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pacavatar.msgs import CenterOfGravity, OperatorCalibration, PressureFrame
from pacavatar.perceive.pressure import ADC_MAX, CogEstimator, MatCalibration, apply_dead_zone, counts_to_force


def _reference_loads(est: CogEstimator, counts) -> np.ndarray:
    c = np.asarray(counts, dtype=np.float64) - est._off
    np.maximum(c, 0.0, out=c)
    if est._divider:
        np.minimum(c, ADC_MAX - 1.0, out=c)
        c = c / (ADC_MAX - c)
    else:
        c = counts_to_force(c, est.mat.curve)
    return c if est._unit_gain else est._gain * c


def _reference_estimate(est: CogEstimator, frame: PressureFrame) -> CenterOfGravity:
    load = _reference_loads(est, frame.counts)
    total = float(load.sum())
    if total < est.mat.presence_threshold:
        x, y = float("nan"), float("nan")
    else:
        xy = load @ est._pos / total
        x, y = float(xy[0]), float(xy[1])
    if not math.isfinite(x):
        return CenterOfGravity(t_s=frame.t_s, x_m=0.0, y_m=0.0, total_load=total, valid=False)
    op = est.operator
    nx, ny = op.normalise(x, y)
    return CenterOfGravity(
        t_s=frame.t_s,
        x_m=x,
        y_m=y,
        total_load=total,
        nx=apply_dead_zone(nx, op.dead_zone),
        ny=apply_dead_zone(ny, op.dead_zone),
        valid=True,
    )


def _bits(cog: CenterOfGravity) -> tuple:
    # repr of a float round-trips exactly (and tells -0.0 from 0.0); nan == nan here
    return tuple(repr(v) for v in dataclasses.astuple(cog))


def _random_estimator(rng: np.random.Generator) -> CogEstimator:
    curve = "divider" if rng.random() < 0.8 else "linear"
    gains = (1.0,) * 16 if rng.random() < 0.5 else tuple(rng.uniform(0.5, 2.0, 16))
    mat = MatCalibration(
        offsets=tuple(rng.uniform(0.0, 400.0, 16)),
        gains=gains,
        curve=curve,
        presence_threshold=float(rng.choice([0.0, 0.5, 3.0, 50.0])),
    )
    op = OperatorCalibration(
        neutral_x_m=float(rng.normal(0.0, 0.03)),
        neutral_y_m=float(rng.normal(0.0, 0.03)),
        range_right_m=float(rng.uniform(0.01, 0.1)),
        range_left_m=float(rng.uniform(0.01, 0.1)),
        range_forward_m=float(rng.uniform(0.01, 0.1)),
        range_back_m=float(rng.uniform(0.01, 0.1)),
        dead_zone=float(rng.uniform(0.0, 0.5)),
    )
    return CogEstimator(mat, op)


def _random_counts(rng: np.random.Generator) -> np.ndarray:
    kind = rng.integers(0, 5)
    if kind == 0:  # nobody seated: counts near the offsets
        c = rng.integers(0, 300, 16)
    elif kind == 1:  # saturated channels
        c = np.where(rng.random(16) < 0.3, ADC_MAX, rng.integers(0, ADC_MAX + 1, 16))
    elif kind == 2:  # one loaded corner (a lean past the range: the clip to -1..1)
        c = np.zeros(16, dtype=np.int64)
        c[rng.integers(0, 16)] = rng.integers(500, ADC_MAX + 1)
    else:
        c = rng.integers(0, ADC_MAX + 1, 16)
    counts = np.asarray(c, dtype="<u2")
    if rng.random() < 0.5:  # as the FSR16 driver hands them over: a read-only view of the frame bytes
        counts = np.frombuffer(counts.tobytes(), dtype="<u2")
    return counts


def test_estimate_matches_the_reference_chain_on_random_frames():
    rng = np.random.default_rng(20261218)
    n_valid = n_invalid = 0
    for i in range(400):
        est = _random_estimator(rng)
        for _ in range(25):
            frame = PressureFrame(t_s=i * 0.01, seq=i, counts=_random_counts(rng))
            got, want = est.estimate(frame), _reference_estimate(est, frame)
            assert _bits(got) == _bits(want), (frame, est.mat, est.operator)
            n_valid += want.valid
            n_invalid += not want.valid
    assert n_valid > 1000 and n_invalid > 100  # both branches were exercised


def test_estimate_matches_on_lists_and_float_counts_and_after_a_new_calibration():
    rng = np.random.default_rng(7)
    est = _random_estimator(rng)
    for _ in range(200):
        counts = _random_counts(rng)
        for c in (counts.tolist(), counts.astype(np.float64), counts.astype(np.float32)):
            frame = PressureFrame(t_s=1.0, seq=1, counts=c)  # type: ignore[arg-type]
            assert _bits(est.estimate(frame)) == _bits(_reference_estimate(est, frame))
        est.operator = _random_estimator(rng).operator  # the node replaces it after calibration
        est.set_mat_calibration(_random_estimator(rng).mat)
    assert est.operator is est._operator


def test_estimate_with_non_finite_offsets_is_invalid_as_before():
    est = CogEstimator(MatCalibration(offsets=(float("nan"),) + (0.0,) * 15))
    frame = PressureFrame(t_s=2.0, seq=3, counts=np.full(16, 2000, dtype=np.uint16))
    got = est.estimate(frame)
    assert not got.valid and _bits(got) == _bits(_reference_estimate(est, frame))


def test_an_unknown_curve_still_raises():
    est = CogEstimator(MatCalibration(curve="cubic"))
    with pytest.raises(ValueError, match="unknown force curve"):
        est.estimate(PressureFrame(t_s=0.0, seq=0, counts=np.full(16, 100, dtype=np.uint16)))


def test_estimate_clips_like_min_max_for_every_float_the_lean_can_be():
    # the clip to -1..1 is written as comparisons: the same value as min(1.0, max(-1.0, n)) for
    # nan, infinities, signed zeros and the bounds themselves
    inf = float("inf")
    for neutral in (0.0, -0.0, 0.1, -0.1, inf, -inf, float("nan"), 1e300, -1e300):
        op = OperatorCalibration(neutral_x_m=neutral, neutral_y_m=-neutral if neutral == neutral else neutral)
        est = CogEstimator(MatCalibration(), op)
        for counts in (np.full(16, 2000, dtype=np.uint16), np.arange(16, dtype=np.uint16) * 200):
            frame = PressureFrame(t_s=0.5, seq=2, counts=counts)
            assert _bits(est.estimate(frame)) == _bits(_reference_estimate(est, frame)), neutral


@pytest.mark.parametrize("offset_range", [(0.0, 400.0), (-50.0, 10.0), (3000.0, 4098.0), (60000.0, 70000.0)])
def test_the_lookup_table_gives_the_formula_for_every_uint16_count(offset_range):
    rng = np.random.default_rng(11)
    for gains in ((1.0,) * 16, tuple(rng.uniform(0.5, 2.0, 16))):
        for curve in ("divider", "linear"):
            est = CogEstimator(MatCalibration(offsets=tuple(rng.uniform(*offset_range, 16)), gains=gains, curve=curve))
            assert est._table is not None
            every = np.arange(1 << 16, dtype=np.uint16)
            for k in range(0, 1 << 16, 4096):  # every count on every channel, 16 frames at a time
                block = every[k : k + 4096].reshape(-1, 16)
                for counts in np.concatenate([block, np.roll(block, 5, axis=1)]):
                    got, want = est.loads(counts), _reference_loads(est, counts)
                    assert got.tobytes() == want.tobytes(), (counts, est.mat.offsets)


def test_loads_without_a_table_for_non_finite_offsets_and_other_inputs():
    est = CogEstimator(MatCalibration(offsets=(float("inf"),) + (1.0,) * 15))
    assert est._table is None
    counts = np.arange(16, dtype=np.uint16) * 300
    assert est.loads(counts).tobytes() == _reference_loads(est, counts).tobytes()
    est = CogEstimator(MatCalibration(offsets=tuple(range(16))))
    for other in (counts.astype(">u2"), counts.astype(np.int64), counts[::-1], counts.reshape(1, 16)):
        assert est.loads(other).tobytes() == _reference_loads(est, other).tobytes()
