"""Causal, held-out scoring of the lean prediction against two baselines from the same run.

At every scoring instant ``t`` (every ``score_period_s`` while driving) three predictions of the
operator's lean are frozen, each made from what was known before ``t``:

* **prediction**: the cognitive platform's place-specific prediction, read out of the
  perceptual -> action association before the lean at ``t`` was learned;
* **constant**: the mean of the leans of this session before ``t``;
* **knn**: a k-nearest-neighbour regression (``knn_k`` neighbours, Euclidean distance, uniform
  weights: scikit-learn's ``KNeighborsRegressor`` is the peer) over the (place, lean) samples seen
  before ``t`` -- this session's, taken every ``sample_period_s``, plus those carried over from
  earlier sessions -- queried at the place. ``knn_predict`` computes it (the mean lean of the
  ``knn_k`` samples nearest the place, samples tied at the k-th distance sharing the last places
  equally): ``tests/learn/test_scoring.py`` requires ``KNeighborsRegressor``'s answer wherever no
  two samples tie. It replaced a scikit-learn fit (a ball tree) at every instant, about 2 ms each,
  1 % of a session's CPU; on recorded sessions the k-NN RMSE moved only where the robot stood
  still, where scikit-learn picks among tied samples by its tree's layout (``docs/cognition.md``).

The **target** is the operator's lean averaged over the next ``horizon_s`` (1 s): the mean of the
leans sampled in ``(t, t + horizon_s]``. Why: the raw lean carries tremor (4-8 Hz) and sway that no
model of place can or should predict, while a 1-s mean keeps what the operator does at that
place (the turn into a curve, the slowing) and spans the horizon over which the prediction is used
(the operator's reaction time, 0.2-0.7 s, plus their posture lag). The scores are the RMS of the
2-D error ``|prediction - target|`` over the scored instants, so none of the three has seen any
lean it is scored on.

An instant needs one lean of this session (the constant's) and ``knn_k`` samples in the store, so
a returning session (whose store holds the loaded model's samples) is first scored at its second
control step: the robot standing at the start, the constant the operator's first lean, k-NN the
earlier sessions' samples there (``docs/cognition.md``, "Prediction at a standing start").
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["PredictionScorer", "ScoringConfig", "knn_predict"]


def knn_predict(samples: np.ndarray, x: float, y: float, k: int) -> np.ndarray:
    """The k-nearest-neighbour regression at ``(x, y)``: the mean ``(nx, ny)`` of the ``k`` rows of
    ``samples`` (``(n, 4)``: ``x_m, y_m, nx, ny``) nearest in Euclidean distance; all rows when
    n <= k. When several rows tie at the k-th distance (a robot standing still leaves many samples
    at one place), they share the remaining places equally: the mean over every way of breaking
    the tie, independent of the samples' order (scikit-learn breaks it by its tree's layout)."""
    n = samples.shape[0]
    if n <= k:
        return np.asarray(samples[:, 2:].mean(axis=0))
    d2 = (samples[:, 0] - x) ** 2 + (samples[:, 1] - y) ** 2
    kth = d2[np.argpartition(d2, k - 1)[k - 1]]
    inside = d2 < kth
    tied = d2 == kth
    m = int(np.count_nonzero(inside))
    total = samples[inside, 2:].sum(axis=0)
    total += samples[tied, 2:].sum(axis=0) * ((k - m) / np.count_nonzero(tied))
    return np.asarray(total / k)


@dataclass(frozen=True)
class ScoringConfig:
    """When and against what the lean prediction is scored (times in seconds)."""

    horizon_s: float = 1.0  # the target is the mean lean over (t, t + horizon_s]
    score_period_s: float = 1.0  # one scoring instant per period while driving
    sample_period_s: float = 0.1  # (place, lean) samples kept for the k-NN peer
    knn_k: int = 10  # neighbours of the k-NN peer (1 s of samples at the sample period)
    max_samples: int = 20_000  # most recent samples kept for the k-NN peer (~33 min)

    def __post_init__(self) -> None:
        if not (self.horizon_s > 0 and self.score_period_s > 0 and self.sample_period_s > 0):
            raise ValueError("horizon_s, score_period_s and sample_period_s must be positive")
        if self.knn_k < 1 or self.max_samples < self.knn_k:
            raise ValueError("need 1 <= knn_k <= max_samples")


class PredictionScorer:
    """Feed ``record`` at the control rate while driving; ``scores()`` at any time.

    ``history`` is the store of ``(x_m, y_m, nx, ny)`` samples the k-NN peer learns from; pass
    the platform's ``association_samples`` so that it holds the samples of earlier sessions (the
    platform starts from the association those sessions built) and keeps this session's for the
    next. Without one the scorer keeps its own (at most ``max_samples``).
    """

    def __init__(self, config: ScoringConfig | None = None,
                 history: deque[tuple[float, float, float, float]] | None = None) -> None:  # fmt: skip
        self.config = config if config is not None else ScoringConfig()
        c = self.config
        self._samples = history if history is not None else deque(maxlen=c.max_samples)
        self._matrix = np.zeros((0, 4))
        self._next_sample_t = -math.inf
        self._next_score_t = -math.inf
        self._lean_sx = self._lean_sy = 0.0  # sum of the leans recorded (the constant peer)
        self._lean_n = 0
        # frozen predictions waiting for their target: (t, pred, const, knn, lean sum, count)
        self._pending: deque[tuple[Any, ...]] = deque()
        self._cum_x = self._cum_y = 0.0  # the same sums, taken before each instant's target
        self._cum_n = 0
        self._sq = [0.0, 0.0, 0.0]  # summed squared errors: prediction, constant, knn
        self._n = 0

    @property
    def samples(self) -> np.ndarray:
        """(n, 4) ``(x_m, y_m, nx, ny)``: the k-NN peer's samples so far."""
        n, m = len(self._samples), self._matrix.shape[0]
        if n != m:
            if m < n and (self._samples.maxlen is None or n < self._samples.maxlen):
                new = np.array(list(itertools.islice(self._samples, m, n)), dtype=np.float64).reshape(-1, 4)
                self._matrix = np.concatenate([self._matrix, new])
            else:  # the store dropped old samples: convert it again
                self._matrix = np.array(self._samples, dtype=np.float64).reshape(-1, 4)
        return self._matrix

    def record(self, t_s: float, place_xy_m: np.ndarray | None, lean_nxy: np.ndarray,
               prediction_nxy: tuple[float, float]) -> None:  # fmt: skip
        """One control step while driving: the lean measured at ``t_s``, the robot's place
        (None if unknown) and the platform's prediction made *before* this lean was learned."""
        c = self.config
        lx, ly = float(lean_nxy[0]), float(lean_nxy[1])
        if not (math.isfinite(lx) and math.isfinite(ly)):
            return
        # 1. the running sum of the leans gives every target as a difference of two sums
        self._cum_x += lx
        self._cum_y += ly
        self._cum_n += 1
        while self._pending and t_s >= self._pending[0][0] + c.horizon_s:
            self._finish(self._pending.popleft())
        if place_xy_m is None:
            px = py = math.nan
        else:
            px, py = float(place_xy_m[0]), float(place_xy_m[1])
        known = math.isfinite(px) and math.isfinite(py)
        # 2. a scoring instant: freeze the three predictions from what came before t_s; its
        # target is the leans recorded after it (the running sums from here on)
        if known and t_s >= self._next_score_t and self._lean_n > 0 and len(self._samples) >= c.knn_k:
            self._next_score_t = t_s + c.score_period_s
            k_pred = knn_predict(self.samples, px, py, c.knn_k)
            const = (self._lean_sx / self._lean_n, self._lean_sy / self._lean_n)
            pred = (float(prediction_nxy[0]), float(prediction_nxy[1]))
            self._pending.append((t_s, pred, const, (float(k_pred[0]), float(k_pred[1])),
                                  self._cum_x, self._cum_y, self._cum_n))  # fmt: skip
        # 3. only now does this lean become known to the baselines
        self._lean_sx += lx
        self._lean_sy += ly
        self._lean_n += 1
        if known and t_s >= self._next_sample_t:
            self._next_sample_t = t_s + c.sample_period_s
            self._samples.append((px, py, lx, ly))

    def _finish(self, p: tuple[Any, ...]) -> None:
        # the leans of (t, t + horizon]: every lean recorded after the instant, up to this one
        n = self._cum_n - p[6]
        if n <= 0:
            return
        tx, ty = (self._cum_x - p[4]) / n, (self._cum_y - p[5]) / n
        for i, (qx, qy) in enumerate((p[1], p[2], p[3])):
            self._sq[i] += (qx - tx) ** 2 + (qy - ty) ** 2
        self._n += 1

    def scores(self) -> dict[str, float]:
        """``prediction_rmse``, ``constant_rmse``, ``knn_rmse`` (normalised lean units; NaN when
        nothing was scored) and ``n_scored``. Instants whose horizon has not ended are left out."""
        if self._n == 0:
            return {"prediction_rmse": math.nan, "constant_rmse": math.nan, "knn_rmse": math.nan, "n_scored": 0}
        r = np.sqrt(np.array(self._sq) / self._n)
        return {
            "prediction_rmse": float(r[0]),
            "constant_rmse": float(r[1]),
            "knn_rmse": float(r[2]),
            "n_scored": int(self._n),
        }
