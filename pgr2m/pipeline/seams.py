"""Seams of a long shot: where two segments' motions meet, softened where they meet faster than the motion moves.

A shot's segments are sampled on their own prompts (:mod:`pgr2m.pipeline.shots`) and decoded at once, so the
decoder's convolutions already join them; where two very different motions meet (a walk's swinging arm and a
bow's) the join can still be faster than anything else in the shot. :func:`soften_seams` finds each seam whose
peak joint speed within ±``SEAM_WINDOW`` frames is above the motion's own peak elsewhere and blends a low-passed
copy of the joints in around it, over a window that grows (0.2 s steps, at most :data:`MAX_SOFTEN_S` either
side) until the seam is no faster than :data:`MARGIN` × that peak, or the best it got. Everything outside the
blend windows is left as it was; the caller puts the joints back on the rig (bone lengths).

Shapes: T frames, J joints; joints (T, J, 3) metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from pgr2m.geometry.time_filters import gaussian_nearest

__all__ = ["SEAM_WINDOW", "MAX_SOFTEN_S", "MARGIN", "Softened", "peak_speeds", "soften_seams"]

#: frames either side of a seam whose joint speeds are the seam's (as :func:`pgr2m.pipeline.shots.seam_report`)
SEAM_WINDOW = 4
#: the longest a seam is softened over, each side (s)
MAX_SOFTEN_S = 1.0
#: a seam is softened until this share of the motion's peak (the rig fit and the clean-up after it move speeds
#: by a few per cent)
MARGIN = 0.95


class Softened(NamedTuple):
    """The joints (T, J, 3) and, per seam, how long it was softened over each side (s; 0: not needed)."""

    joints: np.ndarray
    seconds: tuple[float, ...]


def peak_speeds(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T − 1,) the fastest joint's speed between consecutive frames, m/s."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(-1) * fps


def _near(t: int, seams: Sequence[int], window: int) -> np.ndarray:
    near = np.zeros(t, dtype=bool)
    for f in seams:
        near[max(0, f - window): min(t, f + window)] = True
    return near


def soften_seams(joints: np.ndarray, seams: Sequence[int], fps: float) -> Softened:
    """Soften each seam of ``joints`` (T, J, 3) at frames ``seams`` that is faster than the motion elsewhere."""
    x = np.asarray(joints, dtype=np.float64)
    t = x.shape[0]
    inside = [0 < int(f) < t for f in seams]
    at = [int(f) for f, ok in zip(seams, inside, strict=True) if ok]
    near = _near(t - 1, at, SEAM_WINDOW) if t > 1 else np.zeros(0, dtype=bool)
    if not at or t < 3 or not (~near).any():          # (no frame away from a seam: nothing to compare with)
        return Softened(x, tuple(0.0 for _ in seams))
    limit = MARGIN * float(peak_speeds(x, fps)[~near].max())
    out, took = x.copy(), {}
    for f in at:
        a, b = max(0, f - SEAM_WINDOW), min(t - 1, f + SEAM_WINDOW)
        before = peak_speeds(out, fps)
        if before[a:b].max() <= limit:
            took[f] = 0.0
            continue
        best, best_peak, best_s = out, float(before[a:b].max()), 0.0
        for step in range(1, int(round(MAX_SOFTEN_S / 0.2)) + 1):
            h = max(2, int(round(0.2 * step * fps)))                       # frames each side
            lo, hi = max(0, f - h), min(t, f + h + 1)
            u = np.clip(1.0 - np.abs(np.arange(lo, hi) - f) / h, 0.0, 1.0)
            w = (u * u * (3.0 - 2.0 * u))[:, None, None]                     # smoothstep bump, 1 at the seam
            tried = out.copy()
            tried[lo:hi] = out[lo:hi] + w * (gaussian_nearest(out, h / 2.0, truncate=3.0)[lo:hi] - out[lo:hi])
            speed = peak_speeds(tried, fps)
            # the seam's own frames decide; nothing else in the window may get faster than it was
            span = slice(max(0, lo - 1), min(t - 1, hi))
            if (speed[span] > np.maximum(before[span], limit) + 1e-9).any():
                continue
            peak = float(speed[a:b].max())
            if peak < best_peak:
                best, best_peak, best_s = tried, peak, h / fps
            if peak <= limit:
                break
        out = best
        took[f] = best_s
    return Softened(out, tuple(took.get(int(f), 0.0) if ok else 0.0 for f, ok in zip(seams, inside, strict=True)))
