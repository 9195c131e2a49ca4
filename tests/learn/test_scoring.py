"""Causal, held-out scoring of the lean prediction against the constant and k-NN baselines."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from pacavatar.learn.scoring import PredictionScorer, ScoringConfig, knn_predict

DT = 0.02


def _lean_at(x: float) -> np.ndarray:
    """A course whose lean depends on the place: turn right on x in [2, 3), else straight."""
    return np.array([0.6, 0.3]) if 2.0 <= x % 4.0 < 3.0 else np.array([0.0, 0.7])


def _drive(scorer: PredictionScorer, t0: float, n: int, predict) -> None:
    rng = np.random.default_rng(0)
    for k in range(n):
        t = t0 + k * DT
        x = (0.2 * t) % 4.0
        lean = _lean_at(x) + rng.normal(0, 0.05, 2)
        scorer.record(t, np.array([x, 0.0]), lean, predict(t, x))


def test_nothing_scored_gives_nan_and_zero() -> None:
    s = PredictionScorer().scores()
    assert math.isnan(s["prediction_rmse"]) and math.isnan(s["knn_rmse"]) and s["n_scored"] == 0


def test_a_perfect_place_model_beats_the_constant_and_matches_knn_on_a_second_lap() -> None:
    store: deque = deque(maxlen=20_000)
    first = PredictionScorer(history=store)
    _drive(first, 0.0, 1000, lambda t, x: (0.0, 0.0))  # one lap (20 s) with no model
    assert len(store) > 150  # the samples stay in the shared store
    second = PredictionScorer(history=store)  # the next session starts from them

    # the ideal place model: the lean the place needs, averaged over the next second
    def ideal(t: float, x: float) -> tuple[float, float]:
        xs = (x + 0.2 * np.arange(1, 51) * DT) % 4.0
        m = np.mean([_lean_at(v) for v in xs], axis=0)
        return float(m[0]), float(m[1])

    _drive(second, 100.0, 1000, ideal)
    s = second.scores()
    assert s["n_scored"] > 15  # one instant per second of the 20-s lap
    assert s["prediction_rmse"] < 0.05  # only the lean noise averaged over 1 s remains
    assert s["prediction_rmse"] < 0.3 * s["constant_rmse"]
    assert s["knn_rmse"] < 0.6 * s["constant_rmse"]  # the peer knows the places too


def test_the_target_is_the_future_lean_never_the_past() -> None:
    """A predictor that knows the lean of the next second scores zero; one that repeats the lean
    just measured does not (the scorer cannot be fooled by persistence across a lean step)."""
    cfg = ScoringConfig(score_period_s=0.5, knn_k=1)

    def lean_of(t: float) -> np.ndarray:
        return np.array([0.0, 0.5]) if int(t) % 2 else np.array([0.0, -0.5])

    oracle, echo = PredictionScorer(cfg), PredictionScorer(cfg)
    last = np.zeros(2)
    for k in range(1, 1000):
        t = k * DT
        future = np.mean([lean_of(t + j * DT) for j in range(1, 51)], axis=0)
        lean = lean_of(t)
        oracle.record(t, np.array([0.0, 0.0]), lean, (float(future[0]), float(future[1])))
        echo.record(t, np.array([0.0, 0.0]), lean, (float(last[0]), float(last[1])))
        last = lean
    assert oracle.scores()["prediction_rmse"] == pytest.approx(0.0, abs=0.03)
    assert echo.scores()["prediction_rmse"] > 0.2


def test_bad_config() -> None:
    with pytest.raises(ValueError):
        ScoringConfig(horizon_s=0.0)
    with pytest.raises(ValueError):
        ScoringConfig(knn_k=0)


def test_knn_peer_equals_scikit_learns_kneighborsregressor_without_ties() -> None:
    """The scorer's k-NN (``knn_predict``) is scikit-learn's ``KNeighborsRegressor`` (uniform
    weights, Euclidean), computed without a tree per instant: the same answer on places that never tie."""
    from sklearn.neighbors import KNeighborsRegressor

    rng = np.random.default_rng(3)
    S = np.concatenate([rng.uniform(-2, 2, (700, 2)), rng.normal(0, 0.3, (700, 2))], axis=1)
    for n in (5, 10, 11, 60, 700):
        for q in rng.uniform(-2.5, 2.5, (20, 2)):
            ref = KNeighborsRegressor(n_neighbors=min(10, n)).fit(S[:n, :2], S[:n, 2:]).predict(q[None, :])[0]
            np.testing.assert_allclose(knn_predict(S[:n], q[0], q[1], 10), ref, rtol=0, atol=1e-12)


def test_knn_peer_shares_a_tie_at_the_kth_distance_equally() -> None:
    """A robot standing still leaves many samples at one place: those tied at the k-th distance
    count equally, whatever their order (not the first or last k of them)."""
    near = np.array([[0.0, 0.0, 1.0, 0.0]] * 2)  # two samples nearer than the tie
    tied = np.array([[1.0, 0.0, 0.0, float(v)] for v in range(6)])  # six at distance 1, leans 0..5
    S = np.concatenate([near, tied, [[5.0, 5.0, 9.0, 9.0]]])
    got = knn_predict(S, 0.0, 0.0, 4)  # 2 near + 2 of the 6 tied places: each tied sample 1/3
    np.testing.assert_allclose(got, [(2 * 1.0) / 4, (2 / 6) * 15 / 4], atol=1e-12)
    np.testing.assert_allclose(knn_predict(S[::-1].copy(), 0.0, 0.0, 4), got, atol=1e-12)
    np.testing.assert_allclose(knn_predict(S[:3], 0.0, 0.0, 4), S[:3, 2:].mean(axis=0), atol=1e-12)
