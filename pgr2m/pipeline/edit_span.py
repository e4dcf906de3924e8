"""The edited span laid into the source: weights, seams and joint speeds (paper Sec. III-H, localised edits).

An edit changes frames [a, b) of a motion and nothing else. Inside the span a pose (the *target*: the source's
own joints with the asked change made on the body) is blended in over ``blend`` frames at each seam that has
source frames beyond it, with an eased weight w ∈ [0, 1] (w = 0 outside the span, rising to 1 inside it);
a span that starts at frame 0 or stops at the last frame has no seam on that side and holds w = 1 there.

Blending is done bone by bone, so bone lengths stay those of the source: each bone's direction is turned from
the source's towards the target's along the great circle (the fraction w of the angle between them) and the
skeleton is rebuilt from the root, whose position is interpolated. Frames outside the span are copied from the
source array, untouched: exactly the source.

Shapes: T frames, n = b − a span frames, J joints. Positions in metres, speeds in m/s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError

__all__ = ["BLEND_SECONDS", "span_weights", "blend_span", "joint_speeds", "SeamSpeeds", "seam_speeds",
           "choose_blend"]

#: the default transition at a seam, in seconds (lengthened, up to half the span at each of two seams, while a
#: seam is faster
#: than the motion's own peak joint speed)
BLEND_SECONDS = 0.3


#: the share of a transition spent speeding up (and, at its end, slowing down)
EASE = 0.2


def _ease(x: np.ndarray) -> np.ndarray:
    """Ramp 0 → 1 with a trapezoidal rate.

    It speeds up over the first :data:`EASE` of the way, moves at the steady rate 1 / (1 − EASE) (the smallest
    peak rate of a C¹ ramp with that easing) and slows down over the last.
    """
    c = EASE
    return np.where(x < c, x * x / (2 * c * (1 - c)),
                    np.where(x <= 1 - c, (x - c / 2) / (1 - c), 1 - (1 - x) ** 2 / (2 * c * (1 - c))))


def span_weights(num_frames: int, start: int, stop: int, blend: int) -> np.ndarray:
    """(T,) float64: 0 outside [start, stop), eased ramps of ``blend`` frames inside it at each seam."""
    if not 0 <= start < stop <= num_frames:
        raise InputError(f"frames {start}:{stop} are not a span inside the motion's {num_frames} frames "
                         "(expected 0 <= start < stop <= number of frames)")
    w = np.zeros(num_frames)
    w[start:stop] = 1.0
    if blend <= 0:
        return w
    ramp = _ease(np.arange(1, blend + 1) / (blend + 1))
    n = stop - start
    if start > 0:
        k = min(blend, n)
        w[start:start + k] = np.minimum(w[start:start + k], ramp[:k])
    if stop < num_frames:
        k = min(blend, n)
        w[stop - k:stop] = np.minimum(w[stop - k:stop], ramp[:k][::-1])
    return w


#: bones turned further than this (150°) keep turning about the same side as in the previous frame
OPPOSITE_RAD = np.radians(150.0)


def _rotate_towards(d0: np.ndarray, d1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Turn unit vectors d0 (n, J, 3) towards d1 by the fraction w (n,) of the angle between them."""
    cos = np.clip((d0 * d1).sum(-1), -1.0, 1.0)
    angle = np.arccos(cos)                                                 # (n, J)
    axis = np.cross(d0, d1)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    # opposite directions have no plane of their own: turn about any axis across d0
    other = np.cross(d0, np.array([1.0, 0.0, 0.0]))
    other = np.where(np.linalg.norm(other, axis=-1, keepdims=True) > 1e-6, other,
                     np.cross(d0, np.array([0.0, 0.0, 1.0])))
    axis = np.where(norm > 1e-9, axis, other)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    # nearly opposite directions: the shortest way flips from over to under as the source swings; keep each
    # bone turning about the same side from frame to frame (the other way round is 2π − angle)
    for i in range(1, axis.shape[0]):
        flip = ((axis[i] * axis[i - 1]).sum(-1) < 0) & (angle[i] > OPPOSITE_RAD)
        axis[i, flip] *= -1.0
        angle[i, flip] = 2 * np.pi - angle[i, flip]
    t = (angle * w[:, None])[..., None]
    return d0 * np.cos(t) + np.cross(axis, d0) * np.sin(t) + axis * (axis * d0).sum(-1, keepdims=True) * (1 - np.cos(t))


def blend_span(source: np.ndarray, target: np.ndarray, start: int, weights: np.ndarray,
               parents: Sequence[int]) -> np.ndarray:
    """``source`` (T, J, 3) with frames [start, start + n) blended towards ``target`` (n, J, 3) by ``weights``.

    Returns a new (T, J, 3) array (the source's dtype); frames outside the span are the source's, bit for bit,
    and frames where the weight is 1 are the target's (to float64 rounding).
    """
    src = np.asarray(source)
    out = src.copy()
    n = target.shape[0]
    w = np.asarray(weights, dtype=np.float64)[start:start + n]
    s = src[start:start + n].astype(np.float64)
    tg = np.asarray(target, dtype=np.float64)
    par = list(parents)
    kids = list(range(1, len(par)))
    p = np.array([par[j] for j in kids])
    b0, b1 = s[:, kids] - s[:, p], tg[:, kids] - tg[:, p]                  # (n, J − 1, 3) bones
    l0, l1 = np.linalg.norm(b0, axis=-1), np.linalg.norm(b1, axis=-1)
    d = _rotate_towards(b0 / np.maximum(l0, 1e-12)[..., None], b1 / np.maximum(l1, 1e-12)[..., None], w)
    length = l0 + w[:, None] * (l1 - l0)
    pos = np.empty_like(s)
    pos[:, 0] = s[:, 0] + w[:, None] * (tg[:, 0] - s[:, 0])
    for i, j in enumerate(kids):                                           # parents precede their children
        pos[:, j] = pos[:, par[j]] + length[:, i, None] * d[:, i]
    full = w >= 1.0
    pos[full] = tg[full]
    out[start:start + n] = pos.astype(src.dtype)
    return out


def joint_speeds(positions: np.ndarray, fps: float) -> np.ndarray:
    """(T − 1, J) joint speeds in m/s between consecutive frames."""
    return np.linalg.norm(np.diff(np.asarray(positions, dtype=np.float64), axis=0), axis=-1) * float(fps)


class SeamSpeeds(NamedTuple):
    """Seam speeds: the fastest joint (m/s) across each seam's transition, and the peaks to compare with.

    None where there is no seam on that side; the source's peak is over the whole motion, the edit's where it
    is held (weight 1).
    """

    start: float | None
    stop: float | None
    source_peak: float
    held_peak: float
    pace: float = 1.0              # an edit asked to move faster ("walk faster" 1.5) may be that much faster

    @property
    def worst(self) -> float:
        """The faster of the two seams (0 without seams)."""
        return max([v for v in (self.start, self.stop) if v is not None], default=0.0)

    @property
    def limit(self) -> float:
        """The fastest a seam may be: the source's fastest joint, times the pace asked for.

        An edit that is faster where it is held does not excuse a fast seam; a walk asked to go 1.5 × faster
        may be that much faster.
        """
        return self.source_peak * max(self.pace, 1.0)

    @property
    def ok(self) -> bool:
        """Whether no seam is faster than :attr:`limit`."""
        return self.worst <= self.limit + 1e-6


def seam_speeds(edited: np.ndarray, source: np.ndarray, weights: np.ndarray, start: int, stop: int,
                fps: float, pace: float = 1.0) -> SeamSpeeds:
    """Measure the seam speeds of ``edited`` (T, J, 3): over each transition and across its boundary."""
    v = joint_speeds(edited, fps).max(-1)                                  # (T − 1,) fastest joint
    t = edited.shape[0]
    ramp = (weights > 0) & (weights < 1)
    held = np.flatnonzero(weights >= 1)

    def over(frames: np.ndarray) -> float | None:
        if frames.size == 0:
            return None
        lo, hi = max(int(frames.min()) - 1, 0), min(int(frames.max()) + 1, t - 1)
        return float(v[lo:hi].max()) if hi > lo else None

    mid = (start + stop) / 2
    first = np.flatnonzero(ramp[:int(np.ceil(mid))]) if start > 0 else np.array([], dtype=int)
    last = np.flatnonzero(ramp)[np.flatnonzero(ramp) >= mid] if stop < t else np.array([], dtype=int)
    if start > 0 and first.size == 0:                                      # no ramp: the step itself
        first = np.array([start])
    if stop < t and last.size == 0:
        last = np.array([stop - 1])
    held_v = joint_speeds(edited[held], fps).max() if held.size > 1 and np.all(np.diff(held) == 1) else 0.0
    return SeamSpeeds(over(first), over(last), float(joint_speeds(source, fps).max()) if t > 1 else 0.0,
                      float(held_v), float(pace))


def _limited_weights(source: np.ndarray, target: np.ndarray, start: int, stop: int, fps: float,
                     parents: Sequence[int], limit: float, cap: int) -> np.ndarray:
    """Return weights (T,) that rise from each seam as fast as the joints may move.

    No joint moves faster than ``limit`` m/s, frame by frame, over at most ``cap`` frames (then the rest of the
    way at once).
    """
    t = source.shape[0]
    w = np.zeros(t)
    w[start:stop] = 1.0

    def speed(i: int, wi: float, prev: np.ndarray) -> tuple[float, np.ndarray]:
        pose = blend_span(source[i:i + 1], target[i - start:i - start + 1], 0, np.array([wi]), parents)[0]
        return float(np.linalg.norm(pose.astype(np.float64) - prev, axis=-1).max() * fps), pose.astype(np.float64)

    def ramp(frames: list[int], prev: np.ndarray) -> np.ndarray:
        out, wp = np.ones(len(frames)), 0.0
        for n, i in enumerate(frames[:cap]):
            v, pose = speed(i, 1.0, prev)
            if v <= limit:
                break
            lo, hi = wp, 1.0
            for _ in range(12):
                mid = 0.5 * (lo + hi)
                if speed(i, mid, prev)[0] <= limit:
                    lo = mid
                else:
                    hi = mid
            wp = lo
            out[n] = wp
            prev = speed(i, wp, prev)[1]
        return out

    if start > 0:
        w[start:stop] = np.minimum(w[start:stop], ramp(list(range(start, stop)), source[start - 1].astype(np.float64)))
    if stop < t:
        back = ramp(list(range(stop - 1, start - 1, -1)), source[stop].astype(np.float64))
        w[start:stop] = np.minimum(w[start:stop], back[::-1])
    return w


def choose_blend(source: np.ndarray, target: np.ndarray, start: int, stop: int, fps: float,
                 parents: Sequence[int], blend: int | None,
                 pace: float = 1.0) -> tuple[int, np.ndarray, np.ndarray, SeamSpeeds]:
    """Choose the transition into and out of the span → (blend frames, weights, edited, seam speeds).

    It is ``blend`` frames if given; else the shortest eased one from :data:`BLEND_SECONDS` up to half the
    span whose seams are no faster than the motion's own peak, and failing that a ramp that rises as fast
    as that peak allows) → (blend frames, weights, edited, seam speeds). ``pace``: the speed multiplier a
    locomotion edit asked for (the peak it may reach is the source's times that, when over 1)."""
    t, n = source.shape[0], stop - start
    open_sides = (start > 0) + (stop < t)
    cap = n if open_sides == 1 else max(n // 2, 0)
    if blend is not None:
        if blend < 0:
            raise InputError(f"blend {blend} must be 0 or more frames")
        tries = [min(int(blend), cap)]
    else:
        first = min(max(int(round(BLEND_SECONDS * fps)), 1), cap)
        tries = list(range(first, cap + 1)) or [first]
    for k in tries:
        w = span_weights(t, start, stop, k)
        out = blend_span(source, target, start, w, parents)
        speeds = seam_speeds(out, source, w, start, stop, fps, pace)
        if speeds.ok:
            return k, w, out, speeds
    if blend is None and open_sides:
        limit = 0.995 * speeds.limit
        w = _limited_weights(source, target, start, stop, fps, parents, limit, cap)
        out2 = blend_span(source, target, start, w, parents)
        speeds2 = seam_speeds(out2, source, w, start, stop, fps, pace)
        if speeds2.worst < speeds.worst:
            ramp = (w > 0) & (w < 1)
            k = int(max(ramp[start:start + max(cap, 1)].sum(), ramp[max(stop - cap, start):stop].sum()))
            return k, w, out2, speeds2
    return k, w, out, speeds
