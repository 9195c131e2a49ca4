"""fit_batch's ``gng_u`` argument: the GNG-U removal is compiled only for GNG-U networks
(learn/_gng_kernels.py), and a plain call on a GNG-U network's buffers refuses instead of skipping it."""

from __future__ import annotations

import numpy as np
import pytest

from pacavatar.learn import _gng_kernels as k
from pacavatar.learn.gng import GNGConfig, GrowingNeuralGas


def _grown(cfg: GNGConfig) -> GrowingNeuralGas:
    gng = GrowingNeuralGas(cfg, seed=0)
    gng.partial_fit(np.random.default_rng(5).uniform(-1.0, 1.0, size=(200, 2)))
    return gng


def test_a_plain_gng_passes_none_and_a_gng_u_passes_true():
    assert GrowingNeuralGas(GNGConfig())._gng_u is None
    assert GrowingNeuralGas(GNGConfig(utility_k=2.0))._gng_u is True


def test_the_kernel_refuses_gng_u_buffers_without_gng_u():
    gng = _grown(GNGConfig(max_nodes=20, lambda_steps=20, utility_k=2.0))
    x = np.zeros((3, 2))
    with pytest.raises(ValueError, match="gng_u"):
        k.fit_batch(x, gng._F, gng._G, gng._I, None)  # (None: the plain GNG's compiled kernel)
    with pytest.raises(ValueError, match="gng_u"):
        k.fit_one(x[0], gng._F, gng._G, gng._I, None)
    assert k.fit_batch(x, gng._F, gng._G, gng._I, True) == 3  # with it, the samples are learnt
