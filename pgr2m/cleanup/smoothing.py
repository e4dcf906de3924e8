"""Jitter removal and rigid bones: a zero-phase low-pass on joint positions, then every bone back to its length.

Human motion lives below ~6 Hz; what a decoder adds on top, frame-to-frame shaking, sits between that and the
Nyquist rate (10 Hz at 20 fps). A 4th-order Butterworth low-pass run forwards and backwards (zero phase, so
nothing lags; magnitude 1 / (1 + (f/f_c)^8)) at f_c = 6 Hz keeps a 2 Hz movement to 2·10⁻⁴ of its amplitude and
takes 90 % of the power at 8 Hz. Then :func:`rigid_lengths` walks the tree from the root and puts each child
back at its bone's length along the filtered bone's direction, so the skeleton stays rigid.

Shapes: T frames, J joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

__all__ = ["low_pass", "rigid_lengths", "bone_lengths"]


def bone_lengths(positions: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """(T, J) each joint's distance to its parent (0 for the root)."""
    par = np.array([max(p, 0) for p in parents])
    return np.linalg.norm(positions - positions[:, par], axis=-1)


def low_pass(positions: np.ndarray, fps: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """``positions`` (T, J, 3) filtered at ``cutoff_hz`` forwards and backwards (a copy; unchanged when the
    cutoff is at or above 90 % of the Nyquist rate or the clip is too short to pad)."""
    from scipy.signal import sosfiltfilt

    t = positions.shape[0]
    nyquist = 0.5 * fps
    if cutoff_hz <= 0 or cutoff_hz >= 0.9 * nyquist or t < 4:
        return positions.copy()
    sos = _butter(order, cutoff_hz / nyquist)
    flat = positions.reshape(t, -1)                                     # (T, J·3)
    pad = min(3 * (2 * len(sos) + 1), t - 1)
    return sosfiltfilt(sos, flat, axis=0, padtype="odd", padlen=pad).reshape(positions.shape)


@lru_cache(maxsize=16)
def _butter(order: int, normalised_cutoff: float) -> np.ndarray:
    from scipy.signal import butter

    return butter(order, normalised_cutoff, output="sos")


def rigid_lengths(positions: np.ndarray, parents: Sequence[int], lengths: np.ndarray,
                  frames: np.ndarray | None = None) -> np.ndarray:
    """Joints (T, J, 3) with bone j at ``lengths`` (T, J) along its current direction, the root kept.

    Parents come before children, so one pass from the root places every joint. ``frames`` (T,) bool: only
    those frames are changed."""
    out = positions.copy()
    sel = slice(None) if frames is None else frames
    src = positions[sel]
    new = out[sel]
    for j, p in enumerate(parents):
        if p < 0:
            continue
        d = src[:, j] - src[:, p]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        new[:, j] = new[:, p] + d * (lengths[sel][:, j:j + 1] / np.maximum(n, 1e-12))
    out[sel] = new
    return out
