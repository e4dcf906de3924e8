"""PGR²M's decoded edit laid onto the source's own skeleton, for the limbs an edit names (paper Sec. III-H).

The model edits by codes: the span's pose codes are replaced, its residual codes re-predicted by the Refine
Transformer, and the codes decoded. That decoding (``after``) is a whole new motion in the model's canonical
frame and frame rate, and even where nothing was asked it is not the source (the decoder's reconstruction of
the unedited codes, ``before``, is centimetres to decimetres away). Its *change* is what the model says about
the edit: for every bone, the turn that takes its direction in ``before`` to its direction in ``after``.

:func:`decoded_on_source` makes that change on the source: each bone of the named limbs (the joints the asked
changes may move) is turned, frame by frame, by the decoder's turn for that bone — brought from the canonical
frame into the source's by the heading difference of the source and ``before`` at that frame — and the
skeleton is rebuilt from the source's root with the source's bone lengths; all other joints keep the source's
pose relative to their parents. The editor (:func:`pgr2m.pipeline.edit.edit`) takes this pose for the span
when it reaches every asked change's target at least :data:`~pgr2m.pipeline.edit.REACH_GOAL` of the way, and
the body-side solve (pose moves, label moves) otherwise.

Shapes: n span frames, T_m decoded frames (model rate), J = 22 joints. Positions in metres.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from pgr2m.pipeline.locomotion import heading_rad, turn_y

__all__ = ["decoded_on_source", "model_times"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _turn_between(v: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """v (…, 3) turned by the smallest rotation taking unit d0 onto unit d1 (Rodrigues)."""
    axis = np.cross(d0, d1)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = (d0 * d1).sum(-1, keepdims=True)
    k = axis / np.maximum(s, 1e-12)
    rot = v * c + np.cross(k, v) * s + k * (k * v).sum(-1, keepdims=True) * (1.0 - c)
    return np.where(s > 1e-9, rot, v)


def _sample(j: np.ndarray, times: np.ndarray) -> np.ndarray:
    lo = np.clip(np.floor(times).astype(int), 0, j.shape[0] - 1)
    hi = np.minimum(lo + 1, j.shape[0] - 1)
    f = (times - lo)[:, None, None]
    return j[lo] * (1.0 - f) + j[hi] * f


def model_times(start: int, stop: int, fps: float, model_fps: float) -> np.ndarray:
    """(n,) the model-rate frame of each source frame of [start, stop)."""
    return np.arange(start, stop) * (float(model_fps) / float(fps))


def decoded_on_source(source: np.ndarray, before: np.ndarray, after: np.ndarray, times: np.ndarray,
                      bones: Iterable[int], parents: Sequence[int]) -> np.ndarray | None:
    """Make the decoder's per-bone change from ``before`` to ``after`` (T_m, J, 3) on ``source`` (n, J, 3).

    The change is sampled at model frames ``times`` (n,) and made on the bones ending in ``bones`` (child
    joints). None when the span
    reaches past the decoded frames (the model codes at most its longest motion)."""
    if times.size == 0 or times[-1] > before.shape[0] - 1 or times[-1] > after.shape[0] - 1:
        return None
    src = np.asarray(source, dtype=np.float64)
    db, da = _sample(np.asarray(before, np.float64), times), _sample(np.asarray(after, np.float64), times)
    phi = heading_rad(src) - heading_rad(db)                               # canonical → the source's frame, per frame
    db, da = turn_y(db, phi), turn_y(da, phi)
    chosen = set(bones)
    out = np.empty_like(src)
    out[:, 0] = src[:, 0]
    for j in range(1, src.shape[1]):
        p = parents[j]
        bone = src[:, j] - src[:, p]
        if j in chosen:
            bone = _turn_between(bone, _unit(db[:, j] - db[:, p]), _unit(da[:, j] - da[:, p]))
        out[:, j] = out[:, p] + bone
    return out
