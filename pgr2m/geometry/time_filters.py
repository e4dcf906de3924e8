"""Filters along the time axis, in NumPy alone: a zero-phase Butterworth low-pass, a Gaussian, a running minimum.

They are the textbook filters, written here so that the clean-up (on by default in ``generate``) and the feature
derivation do not import ``scipy.signal`` (0.7–1.0 s of start-up on its own) or ``scipy.ndimage`` (0.27 s);
the tests check them against those. Edges: the Gaussian and the minimum repeat the first and last samples
(scipy's ``mode="nearest"``).

* **Design** (:func:`butter_sos`): the analog prototype's poles ``exp(iπ(2k + N − 1) / 2N)``, k = 1…N, scaled
  to the pre-warped cutoff ``4 tan(π w / 2)`` (w the cutoff as a fraction of the Nyquist rate), mapped to the
  z-plane by the bilinear transform; all N zeros at z = −1. Each conjugate pole pair is one second-order
  section ``[b0, b1, b2, 1, a1, a2]`` (an odd order adds one first-order section), each scaled to unit gain at
  DC, so the cascade is exactly unit gain at DC.
* **Filtering** (:func:`filtfilt_sos`): the signal is extended at both ends by its odd reflection (``2 x[0] −
  x[k]``), filtered forwards with each section's state started at its steady state for a constant input equal
  to the first sample (so a constant signal passes unchanged), then the result backwards the same way, and the
  extension cut off. Sections run in direct form II transposed, in float64. The whole operation is linear, so
  for clips of up to ``OPERATOR_MAX_T`` samples it is made once per (filter, length) as a T × T matrix (the
  filtering of the identity) and then applied as one product; longer clips run the recursion directly.

Shapes: T samples along axis 0, any number of channels after it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["butter_sos", "filtfilt_sos", "gaussian_nearest", "minimum_nearest", "OPERATOR_MAX_T"]

OPERATOR_MAX_T = 640   # clips up to this length use a cached T × T operator (≤ 3.3 MB each, 8 kept)


def butter_sos(order: int, cutoff: float) -> np.ndarray:
    """Second-order sections (S, 6) of an ``order``-th order Butterworth low-pass; ``cutoff`` in (0, 1) of Nyquist."""
    if order < 1 or not 0.0 < cutoff < 1.0:
        raise ValueError(f"Butterworth low-pass needs order ≥ 1 and 0 < cutoff < 1 (of Nyquist); got {order}, {cutoff}")
    k = np.arange(1, order + 1)
    analog = np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order)) * (4.0 * np.tan(np.pi * cutoff / 2.0))
    poles = (4.0 + analog) / (4.0 - analog)                              # bilinear transform, fs = 2
    sections = []
    for p in poles[: order // 2]:                                        # one of each conjugate pair
        a1, a2 = -2.0 * p.real, abs(p) ** 2
        g = (1.0 + a1 + a2) / 4.0                                        # unit gain at z = 1
        sections.append([g, 2.0 * g, g, 1.0, a1, a2])
    if order % 2:
        p = poles[order // 2].real                                       # the real pole
        g = (1.0 - p) / 2.0
        sections.append([g, g, 0.0, 1.0, -p, 0.0])
    return np.array(sections, dtype=np.float64)


def _steady_state(sos: np.ndarray) -> np.ndarray:
    """(S, 2) each section's state for a unit constant input to the cascade."""
    zi = np.zeros((len(sos), 2))
    level = 1.0                                                          # the section's constant input
    for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        out = level * (b0 + b1 + b2) / (1.0 + a1 + a2)
        zi[s, 1] = b2 * level - a2 * out
        zi[s, 0] = b1 * level - a1 * out + zi[s, 1]
        level = out
    return zi


def _run(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """Filter x (T, C) through the cascade from states zi (S, 2, C), direct form II transposed."""
    y = np.empty_like(x)
    coeffs = [tuple(float(v) for v in row) for row in sos]
    z = [(zi[s, 0].copy(), zi[s, 1].copy()) for s in range(len(sos))]
    for n in range(x.shape[0]):
        v = x[n]
        for s, (b0, b1, b2, _, a1, a2) in enumerate(coeffs):
            z0, z1 = z[s]
            out = b0 * v + z0
            z[s] = (b1 * v - a1 * out + z1, b2 * v - a2 * out)
            v = out
        y[n] = v
    return y


def filtfilt_sos(sos: np.ndarray, x: np.ndarray, pad: int) -> np.ndarray:
    """Zero-phase filtering of x (T, …) along axis 0 with odd extension of ``pad`` samples (0 ≤ pad < T)."""
    t = x.shape[0]
    if not 0 <= pad < t:
        raise ValueError(f"padding of {pad} samples needs a signal longer than that; got {t}")
    flat = np.asarray(x, dtype=np.float64).reshape(t, -1)                 # (T, C)
    if t <= OPERATOR_MAX_T:
        sos = np.ascontiguousarray(sos, dtype=np.float64)
        return (_operator(sos.tobytes(), len(sos), t, pad) @ flat).reshape(x.shape)
    return _filtfilt(sos, flat, pad).reshape(x.shape)


@lru_cache(maxsize=8)
def _operator(sos_bytes: bytes, sections: int, t: int, pad: int) -> np.ndarray:
    """(T, T) M with filtfilt(x) = M @ x: column j is the filtering of the j-th unit impulse."""
    sos = np.frombuffer(sos_bytes, dtype=np.float64).reshape(sections, 6)
    op = _filtfilt(sos, np.eye(t), pad)
    op.setflags(write=False)                                             # shared by every caller (cached)
    return op


def _filtfilt(sos: np.ndarray, flat: np.ndarray, pad: int) -> np.ndarray:
    """Run the extension and both recursions on flat (T, C) float64."""
    ext = np.concatenate([2.0 * flat[:1] - flat[pad:0:-1], flat, 2.0 * flat[-1:] - flat[-2:-pad - 2:-1]])
    zi = _steady_state(sos)[:, :, None]                                  # (S, 2, 1)
    y = _run(sos, ext, zi * ext[0])
    y = _run(sos, y[::-1], zi * y[-1])[::-1]
    return y[pad: pad + flat.shape[0]]


def gaussian_nearest(x: np.ndarray, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """x (T, …) smoothed along axis 0 by a normalised Gaussian of ``sigma`` samples, cut at ``truncate`` σ."""
    radius = int(truncate * float(sigma) + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / float(sigma)) ** 2)
    taps /= taps.sum()
    arr = np.asarray(x)
    out_dtype = np.result_type(arr.dtype, np.float32)
    padded = np.concatenate([np.repeat(arr[:1], radius, 0), arr, np.repeat(arr[-1:], radius, 0)]).astype(np.float64)
    t = arr.shape[0]
    out = taps[radius] * padded[radius: radius + t]
    for k in range(1, radius + 1):                                       # symmetric pairs of taps
        out += taps[radius + k] * (padded[radius + k: radius + k + t] + padded[radius - k: radius - k + t])
    return out.astype(out_dtype, copy=False)


def minimum_nearest(x: np.ndarray, size: int) -> np.ndarray:
    """x (T, …) replaced by its minimum over a window of ``size`` samples along axis 0 (centred as scipy's)."""
    arr = np.asarray(x)
    if size <= 1:
        return arr.copy()
    before = size // 2
    after = size - 1 - before
    padded = np.concatenate([np.repeat(arr[:1], before, 0), arr, np.repeat(arr[-1:], after, 0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, size, axis=0)   # (T, …, size)
    return windows.min(axis=-1)
