"""The time filters (Butterworth low-pass, Gaussian, running minimum) against scipy.signal / scipy.ndimage, independent
implementations of the same filters."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d, minimum_filter1d
from scipy.signal import butter, sosfiltfilt, sosfreqz

from pgr2m.geometry import time_filters
from pgr2m.geometry.time_filters import (
    OPERATOR_MAX_T,
    butter_sos,
    filtfilt_sos,
    gaussian_nearest,
    minimum_nearest,
)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 8])
@pytest.mark.parametrize("cutoff", [0.05, 0.2, 0.5, 0.9])
def test_design_has_scipys_frequency_response(order, cutoff):
    _, ours = sosfreqz(butter_sos(order, cutoff), worN=512)
    _, ref = sosfreqz(butter(order, cutoff, output="sos"), worN=512)
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    assert abs(np.prod([s[:3].sum() / s[3:].sum() for s in butter_sos(order, cutoff)]) - 1.0) < 1e-12  # DC gain 1


@pytest.mark.parametrize("t", [2, 5, 16, 80, OPERATOR_MAX_T, OPERATOR_MAX_T + 37])
def test_filtfilt_matches_scipy_on_both_paths(t):
    # up to OPERATOR_MAX_T the cached T × T operator, above it the recursion itself
    x = np.random.default_rng(t).normal(size=(t, 7, 3)).cumsum(0)
    sos = butter_sos(4, 0.5)
    pad = min(15, t - 1)
    ref = sosfiltfilt(butter(4, 0.5, output="sos"), x, axis=0, padtype="odd", padlen=pad)
    out = filtfilt_sos(sos, x, pad)
    assert out.shape == x.shape and out.dtype == np.float64
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_operator_and_recursion_agree_and_constants_pass():
    x = np.random.default_rng(1).normal(size=(120, 4))
    sos = butter_sos(4, 0.3)
    direct = time_filters._filtfilt(sos, x, 15)
    np.testing.assert_allclose(filtfilt_sos(sos, x, 15), direct, atol=1e-12)
    const = np.full((50, 3), 2.5)
    np.testing.assert_allclose(filtfilt_sos(sos, const, 15), const, atol=1e-12)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="0 < cutoff < 1"):
        butter_sos(4, 1.2)
    with pytest.raises(ValueError, match="padding of 10 samples"):
        filtfilt_sos(butter_sos(2, 0.5), np.zeros((10, 2)), 10)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("t", [1, 3, 80, 500])
@pytest.mark.parametrize("sigma", [0.5, 2.0, 20.0])
def test_gaussian_matches_scipy_nearest(dtype, t, sigma):
    x = np.random.default_rng(t).normal(size=(t, 4, 3)).astype(dtype)
    ref = gaussian_filter1d(x, sigma, axis=0, mode="nearest")
    out = gaussian_nearest(x, sigma)
    assert out.dtype == ref.dtype and out.shape == ref.shape
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6 if dtype == np.float32 else 1e-12)


@pytest.mark.parametrize("t", [1, 3, 10, 80])
@pytest.mark.parametrize("size", [1, 2, 3, 4, 7, 25])
def test_running_minimum_matches_scipy_nearest(t, size):
    x = np.random.default_rng(size).normal(size=(t,))
    np.testing.assert_array_equal(minimum_nearest(x, size), minimum_filter1d(x, size, mode="nearest"))
