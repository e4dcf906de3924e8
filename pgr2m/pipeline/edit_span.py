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
from pgr2m.geometry.skeleton import T2M
from pgr2m.pipeline.edit_feet import STANCE_SHARE, leg_weights
from pgr2m.pipeline.edit_seams import SeamSpeeds, seam_speeds
from pgr2m.pipeline.locomotion import standing_feet

__all__ = ["BLEND_SECONDS", "span_weights", "blend_span", "choose_blend", "Blend"]

#: the default transition at a seam, in seconds (lengthened, up to half the span at each of two seams, while a
#: seam is faster
#: than the motion's own peak joint speed)
BLEND_SECONDS = 0.3
#: ... and the speed-limited ramp (no eased blend keeps the seams under the limit) rises no faster than over this
MIN_RAMP_SECONDS = 0.1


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


def _shortest(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the shortest turn from unit u to unit v (..., 3) → (unit axes, angles in radians).

    Where the two agree or are opposite (no plane of their own) the axis is any one across u."""
    angle = np.arccos(np.clip((u * v).sum(-1), -1.0, 1.0))
    axis = np.cross(u, v)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    other = np.cross(u, np.array([1.0, 0.0, 0.0]))
    other = np.where(np.linalg.norm(other, axis=-1, keepdims=True) > 1e-6, other,
                     np.cross(u, np.array([0.0, 0.0, 1.0])))
    axis = np.where(norm > 1e-9, axis, other)
    return axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12), angle


def _turns(d0: np.ndarray, d1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the turns from unit vectors d0 (n, J, 3) to d1 → (unit axes (n, J, 3), angles (n, J), radians).

    Frames are taken in order: each takes the shortest turn or the other way round, whichever is nearer the
    frame before's, so the turns of frame i depend on the frames before it (never on the weights).
    """
    axis, angle = _shortest(d0, d1)                                        # (n, J, 3), (n, J)
    # nearly opposite directions: the shortest way flips from over to under as the source swings past the
    # target's antipode, and a part-way turn would jump to the other side. Each frame takes, of its two turns
    # (the shortest, and the other way round: −axis by 2π − angle), the one whose rotation vector is nearer the
    # frame before's, so that a bone posed at any fixed weight moves continuously with the source
    for i in range(1, axis.shape[0]):
        prev = axis[i - 1] * angle[i - 1, :, None]                         # (J, 3) rotation vectors
        short = axis[i] * angle[i, :, None]
        other = -axis[i] * (2 * np.pi - angle[i])[:, None]
        flip = np.linalg.norm(other - prev, axis=-1) < np.linalg.norm(short - prev, axis=-1)
        axis[i, flip] *= -1.0
        angle[i, flip] = 2 * np.pi - angle[i, flip]
    return axis, angle


#: a bone whose turn towards the target exceeds this (120°) somewhere in the span turns about one axis over the
#: whole span (the plane of a turn between nearly opposite directions swings with the source; a part-way pose
#: would swing with it)
WIDE_TURN_RAD = np.radians(120.0)


def _rotate(v: np.ndarray, axis: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) turned about unit ``axis`` (..., 3) by ``t`` (...) radians (right-handed)."""
    t = t[..., None]
    return v * np.cos(t) + np.cross(axis, v) * np.sin(t) + axis * (axis * v).sum(-1, keepdims=True) * (1 - np.cos(t))


def _fixed_axis_turns(d0: np.ndarray, d1: np.ndarray, axis: np.ndarray, angle: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """One bone's turns over the span (d0, d1: (n, 3)) about one axis, then the small rest of the way.

    The axis is the mean of the frames' (continuous) rotation vectors; the first turn is about it, by the angle
    between the two directions' projections across it (unwrapped over the frames); the second is the shortest
    turn from there to d1. None when the mean vanishes (the frames disagree about the side).
    """
    mean = (axis * angle[:, None]).sum(0)
    if np.linalg.norm(mean) < 1e-6:
        return None
    a = mean / np.linalg.norm(mean)
    p0, p1 = d0 - np.outer(d0 @ a, a), d1 - np.outer(d1 @ a, a)
    theta = np.unwrap(np.arctan2((np.cross(p0, p1) @ a), (p0 * p1).sum(-1)))
    ref = (axis @ a) * angle                                          # the per-frame turns, about a
    theta += 2 * np.pi * np.round(np.median(ref - theta) / (2 * np.pi))
    first = np.broadcast_to(a, d0.shape).copy()
    second, rest = _shortest(_rotate(d0, first, theta), d1)
    return first, theta, second, rest


class _SpanBlend:
    """A span's bone-by-bone blend from its source frames (n, J, 3) towards its target, its turns worked out once.

    Any frame can so be posed at any weight exactly as the whole span's blend poses it.
    Each bone turns by w of its turn: the great circle from the source's direction to the target's, frame by
    frame; a bone turned wider than :data:`WIDE_TURN_RAD` somewhere in the span turns by w about one axis for
    the whole span and then by w of the small rest of the way, so that at any fixed weight it moves smoothly
    with the source. At w = 1 every bone points where the target's does.
    """

    def __init__(self, source: np.ndarray, target: np.ndarray, parents: Sequence[int],
                 stance: np.ndarray | None = None) -> None:
        self.s, self.tg = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
        self.stance = stance               # (n, 2) where the source stands on each foot (left, right), or None
        self.par = list(parents)
        self.kids = list(range(1, len(self.par)))
        # the T2M legs (hip, knee, ankle, toe), for the feet's own blend; another skeleton blends bone by bone
        from pgr2m.cleanup.legs import find_legs

        t2m = tuple(self.par) == tuple(T2M.parents)
        self.legs = tuple(leg[:4] for leg in find_legs(T2M.joint_names, T2M.parents)) if t2m else ()
        self.moved = tuple(bool(np.abs(self.tg[:, leg[1:]] - self.s[:, leg[1:]]).max() > 1e-9) if self.s.size else
                           False for leg in self.legs)          # the legs the edit moves (knee, ankle or toe)
        p = np.array([self.par[j] for j in self.kids])
        b0, b1 = self.s[:, self.kids] - self.s[:, p], self.tg[:, self.kids] - self.tg[:, p]   # (n, J − 1, 3)
        self.l0, self.l1 = np.linalg.norm(b0, axis=-1), np.linalg.norm(b1, axis=-1)
        self.d0 = b0 / np.maximum(self.l0, 1e-12)[..., None]
        d1 = b1 / np.maximum(self.l1, 1e-12)[..., None]
        self.axis, self.angle = _turns(self.d0, d1)                      # (n, J − 1, 3), (n, J − 1)
        self.axis2 = np.broadcast_to(np.array([0.0, 1.0, 0.0]), self.axis.shape).copy()
        self.angle2 = np.zeros_like(self.angle)
        if self.angle.shape[0]:
            for k in np.flatnonzero(self.angle.max(axis=0) > WIDE_TURN_RAD):
                turns = _fixed_axis_turns(self.d0[:, k], d1[:, k], self.axis[:, k], self.angle[:, k])
                if turns is not None:
                    self.axis[:, k], self.angle[:, k], self.axis2[:, k], self.angle2[:, k] = turns

    def leg_weights(self, w: np.ndarray, seam_before: bool, seam_after: bool) -> np.ndarray:
        """Return each leg's weight (n, 2) for the span's weights ``w`` (n,).

        Held while its foot stands where the edit moves the leg (:func:`pgr2m.pipeline.edit_feet.leg_weights`),
        else the body's."""
        out = np.repeat(np.asarray(w, dtype=np.float64)[:, None], 2, axis=1)
        if self.stance is not None and any(self.moved):
            own = leg_weights(w, self.stance, seam_before, seam_after)
            for f, moved in enumerate(self.moved):
                if moved:
                    out[:, f] = own[:, f]
        return out

    def pose(self, rows: np.ndarray, w: np.ndarray, leg_w: np.ndarray | None = None) -> np.ndarray:
        """Frames ``rows`` (m,) of the span posed at weights ``w`` (m,) → (m, J, 3) float64.

        ``leg_w`` (m, 2): the legs' own weights (:func:`pgr2m.pipeline.edit_feet.leg_weights`; default ``w``)."""
        d = _rotate(self.d0[rows], self.axis[rows], self.angle[rows] * w[:, None])
        d = _rotate(d, self.axis2[rows], self.angle2[rows] * w[:, None])
        length = self.l0[rows] + w[:, None] * (self.l1[rows] - self.l0[rows])
        s, tg = self.s[rows], self.tg[rows]
        pos = np.empty_like(s)
        pos[:, 0] = s[:, 0] + w[:, None] * (tg[:, 0] - s[:, 0])
        for i, j in enumerate(self.kids):                                  # parents precede their children
            pos[:, j] = pos[:, self.par[j]] + length[:, i, None] * d[:, i]
        lw = np.repeat(w[:, None], 2, axis=1) if leg_w is None else leg_w
        dy = np.zeros(pos.shape[0])
        if self.stance is not None and any(self.moved):
            # feet placed: the target's body sank (or rose) for the feet's new places, so it goes up and down
            # with the feet's progress, not the body's (a standing foot that waits for its step keeps the body
            # where the source has it: a goodbye's pelvis sank 3 cm for feet that never moved)
            feet_w = np.max([lw[:, f] for f, moved in enumerate(self.moved) if moved], axis=0)
            dy = (np.minimum(w, feet_w) - w) * (tg[:, 0, 1] - s[:, 0, 1])
            pos[:, :, 1] += dy[:, None]
        if self.legs:                               # planted feet stay planted through the blend
            self._feet_between(pos, s, tg, lw, w)
        full = w >= 1.0
        own = np.zeros(pos.shape[:2], dtype=bool)   # (m, J) a standing leg's knee, ankle, toe wait for its step
        for f, leg in enumerate(self.legs):
            own[np.ix_(full & (lw[:, f] < 1.0) & self.moved[f], list(leg[1:]))] = True
        take = full[:, None] & ~own
        pos[take] = tg[take]
        pos[..., 1] += np.where(take, dy[:, None], 0.0)
        return pos

    def _feet_between(self, pos: np.ndarray, s: np.ndarray, tg: np.ndarray, lw: np.ndarray, w_body: np.ndarray
                      ) -> None:
        """Put each leg whose foot the target moves or keeps (n, J, 3) on the blend of the two feet's places.

        Bone by bone, a crouch's blend swung the feet down: the pelvis comes down by w of the way while each leg
        bone has turned w of its turn, and the two do not keep a foot where it stands (a bow's "bend the knees
        more": ankles and toes 2.1–2.6 cm under the take's lowest in the blends). So the ankle and the toe go to
        w of the way between their source and target places and the leg is solved by two-bone IK from the
        blended hip, its knee on the blended knee's side; the leg's bones keep their blended lengths. ``lw``
        (n, 2): each leg's weight along the floor (the body's, or one held while its foot stands:
        :mod:`.edit_feet`); up and down the feet go at the body's, ``w_body`` (n,)."""
        from pgr2m.geometry.limb_ik import two_bone_ik

        if s.shape[0] == 0:
            return
        lat = pos[:, 1] - pos[:, 2]                                           # left hip − right hip
        ahead = np.cross(lat, np.array([0.0, 1.0, 0.0]))                      # the body's forward: a last hint
        for f, (hip, knee, ankle, toe) in enumerate(self.legs):
            if np.abs(tg[:, [knee, ankle, toe]] - s[:, [knee, ankle, toe]]).max() <= 1e-9:
                continue                             # the edit leaves this leg as it is
            w = lw[:, f, None] * np.array([1.0, 0.0, 1.0]) + w_body[:, None] * np.array([0.0, 1.0, 0.0])
            want_a = s[:, ankle] + w * (tg[:, ankle] - s[:, ankle])       # along the floor at the leg's weight,
            want_t = s[:, toe] + w * (tg[:, toe] - s[:, toe])             # up at the body's (a lift is no slide)
            l1 = np.linalg.norm(pos[:, knee] - pos[:, hip], axis=-1)
            l2 = np.linalg.norm(pos[:, ankle] - pos[:, knee], axis=-1)
            foot = np.linalg.norm(pos[:, toe] - pos[:, ankle], axis=-1)
            # the knee's side goes from the source's to the target's at the leg's weight along the floor, so a
            # leg that waits for its step keeps the source's knee (the blended knee's side swung a goodbye's
            # straight standing knees 0.7-1.6 cm)
            side_s = s[:, knee] - 0.5 * (s[:, hip] + s[:, ankle])
            side = side_s + lw[:, f, None] * (tg[:, knee] - 0.5 * (tg[:, hip] + tg[:, ankle]) - side_s)
            limb = two_bone_ik(pos[:, hip], want_a, l1, l2,
                               [side, pos[:, knee] - 0.5 * (pos[:, hip] + pos[:, ankle]), side_s, ahead], slack=1e-6)
            pos[:, knee], pos[:, ankle] = limb.middle, limb.end
            pos[:, toe] = limb.end + (want_t - limb.end) * (foot / np.maximum(          # (T2M's toes are leaves)
                np.linalg.norm(want_t - limb.end, axis=-1), 1e-12))[:, None]


def blend_span(source: np.ndarray, target: np.ndarray, start: int, weights: np.ndarray,
               parents: Sequence[int]) -> np.ndarray:
    """``source`` (T, J, 3) with frames [start, start + n) blended towards ``target`` (n, J, 3) by ``weights``.

    Returns a new (T, J, 3) array (the source's dtype); frames outside the span are the source's, bit for bit,
    and frames where the weight is 1 are the target's (to float64 rounding).
    """
    n = target.shape[0]
    return _laid(source, _SpanBlend(np.asarray(source)[start:start + n], target, parents), start, weights)


def _laid(source: np.ndarray, span: _SpanBlend, start: int, weights: np.ndarray) -> np.ndarray:
    """:func:`blend_span` with the span's turns already worked out (``span`` over frames [start, start + n)).

    Where the span knows the source's stances, each leg it moves is blended at its own weight along the floor
    (:meth:`_SpanBlend.leg_weights`)."""
    src = np.asarray(source)
    out = src.copy()
    n = span.s.shape[0]
    w = np.asarray(weights, dtype=np.float64)[start:start + n]
    lw = span.leg_weights(w, start > 0, start + n < src.shape[0])
    out[start:start + n] = span.pose(np.arange(n), w, lw).astype(src.dtype)
    return out


def _limited_weights(source: np.ndarray, span: _SpanBlend, start: int, stop: int, fps: float, limit: float,
                     cap: int) -> np.ndarray:
    """Return weights (T,) that rise from each seam as fast as the joints may move.

    No joint moves faster than ``limit`` m/s, frame by frame, over at most ``cap`` frames (then the rest of the
    way at once); each frame posed with ``span``'s turns, as the whole span's blend poses it. Nor does the weight
    rise faster than over :data:`MIN_RAMP_SECONDS`: the limit is the motion's fastest joint (a swinging foot's
    4.9 m/s), and a ramp of one frame passed it while a standing foot snapped 12–15 cm sideways (an audit).
    """
    t = source.shape[0]
    step_most = 1.0 / max(int(round(MIN_RAMP_SECONDS * fps)), 1)     # the weight's largest rise in one frame
    w = np.zeros(t)
    w[start:stop] = 1.0
    dtype = np.asarray(source).dtype

    def speed(i: int, wi: float, prev: np.ndarray) -> tuple[float, np.ndarray]:
        pose = span.pose(np.array([i - start]), np.array([wi]))[0].astype(dtype).astype(np.float64)
        return float(np.linalg.norm(pose - prev, axis=-1).max() * fps), pose

    def ramp(frames: list[int], prev: np.ndarray) -> np.ndarray:
        out, wp = np.ones(len(frames)), 0.0
        for n, i in enumerate(frames[:cap]):
            most = min(1.0, wp + step_most)
            if most >= 1.0 and speed(i, 1.0, prev)[0] <= limit:
                break
            lo, hi = wp, most
            if speed(i, most, prev)[0] <= limit:
                lo = most
            else:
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


class Blend(NamedTuple):
    """The transition :func:`choose_blend` chose."""

    frames: int                # blend frames at each seam (the ramp's length where the speed limit shaped it)
    weights: np.ndarray        # (T,) the body's weight: 0 outside the span, 1 where the edit is held
    edited: np.ndarray         # (T, J, 3) the edit laid into the source
    speeds: SeamSpeeds
    legs: np.ndarray           # (T, 2) each leg's weight along the floor (left, right): :mod:`.edit_feet`


def choose_blend(source: np.ndarray, target: np.ndarray, start: int, stop: int, fps: float,
                 parents: Sequence[int], blend: int | None,
                 pace: float = 1.0, base: np.ndarray | None = None, hold_feet: bool = False) -> Blend:
    """Choose the transition into and out of the span → :class:`Blend` (frames, weights, edited, seam speeds).

    It is ``blend`` frames if given; else the shortest eased one from :data:`BLEND_SECONDS` up to half the
    span whose seams are no faster than the motion's own peak, and failing that a ramp that rises as fast
    as that peak allows) → (blend frames, weights, edited, seam speeds). ``pace``: the speed multiplier a
    locomotion edit asked for (the peak it may reach is the source's times that, when over 1). ``base``: the
    motion the target is blended into, when it is not the source (a locomotion edit's, carried on past the
    span); the seams' limit stays the source's peak. ``hold_feet``: the edit places the feet (apart, together,
    one lifted), so a foot the source stands on waits for its next step to move (:mod:`.edit_feet`); an edit of a
    leg's shape (a knee straightened) is blended as the rest of the body is."""
    peak_of = source
    source = peak_of if base is None else base
    if source.shape != peak_of.shape:
        raise InputError(f"the blend's base motion {source.shape} and the source {peak_of.shape} differ in shape")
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
    stance = None                                  # where the source stands on each foot (T2M legs only)
    if hold_feet and tuple(parents) == tuple(T2M.parents) and t >= 3:
        stance = standing_feet(np.asarray(source, dtype=np.float64), fps)[0][start:stop] > STANCE_SHARE
    span = _SpanBlend(np.asarray(source)[start:stop], target, parents, stance)   # the same for every try

    def legs(w: np.ndarray) -> np.ndarray:
        out = np.zeros((t, 2))
        out[start:stop] = span.leg_weights(w[start:stop], start > 0, stop < t)
        return out

    for k in tries:
        w = span_weights(t, start, stop, k)
        out = _laid(source, span, start, w)
        speeds = seam_speeds(out, peak_of, w, start, stop, fps, pace)
        if speeds.ok:
            return Blend(k, w, out, speeds, legs(w))
    if blend is None and open_sides:
        limit = 0.995 * speeds.limit
        w2 = _limited_weights(source, span, start, stop, fps, limit, cap)
        out2 = _laid(source, span, start, w2)
        speeds2 = seam_speeds(out2, peak_of, w2, start, stop, fps, pace)
        if speeds2.worst < speeds.worst:
            ramp = (w2 > 0) & (w2 < 1)
            k = int(max(ramp[start:start + max(cap, 1)].sum(), ramp[max(stop - cap, start):stop].sum()))
            return Blend(k, w2, out2, speeds2, legs(w2))
    return Blend(k, w, out, speeds, legs(w))
