"""The numpy Welch spectrum, linear detrend and chi-square quantile agree with scipy's to rounding
(the report and the tremor test no longer import scipy.signal or scipy.stats)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss
import scipy.stats as st

from pacavatar.record.metrics import cog_spectrum, detrend_linear, welch_psd


@pytest.mark.parametrize("n,nperseg", [(16400, 512), (1000, 256), (777, 255), (300, 300), (513, 257)])
def test_welch_is_scipys(n, nperseg):
    x = np.random.default_rng(n).normal(size=n).cumsum() + np.linspace(0, 3, n)
    f, p = ss.welch(x, fs=100.0, nperseg=nperseg, detrend="linear")
    g, q = welch_psd(x, 100.0, nperseg)
    np.testing.assert_array_equal(f, g)
    np.testing.assert_allclose(q, p, rtol=1e-11)


def test_cog_spectrum_finds_a_tremor():
    t = np.arange(3000) / 100.0
    x = 0.002 * np.sin(2 * np.pi * 5.3 * t) + np.random.default_rng(0).normal(0, 1e-4, t.size)
    f, p = cog_spectrum(t, x, 100.0)
    assert abs(f[np.argmax(p)] - 5.3) < 0.2


@pytest.mark.parametrize("shape,axis", [((5, 2, 400), -1), ((2, 400), 1), ((400, 3), 0), ((1,), 0)])
def test_detrend_is_scipys(shape, axis):
    W = np.random.default_rng(2).normal(size=shape).cumsum(axis=axis)
    np.testing.assert_allclose(detrend_linear(W, axis=axis), ss.detrend(W, axis=axis, type="linear"), atol=1e-12)


def test_the_tremor_threshold_is_the_chi2_quantile():
    from scipy.special import chdtri

    for k in (2, 10, 60):
        for a in (0.01 / 50, 0.01 / 400):
            assert chdtri(2 * k, a) == pytest.approx(st.chi2.ppf(1 - a, 2 * k), rel=1e-12)
