"""Locomotion moves: instructions about where and how fast the body travels ("turn left", "walk faster", "stop").

Every other editing rule keeps the root's path (:mod:`pgr2m.pipeline.pose_moves` moves limbs relative to the
root). A locomotion move changes the path itself from the span's first frame (where the moved body *is* the
source, so the first seam is continuous by construction), and the motion goes on from where the span left it:

* **turn** (side left / right, ``degrees``): the heading turns by ``degrees`` (towards the character's left
  = about +Y, its facing +Z turning to +X) over the first half of the span, then holds. The source's own
  travel, frame by frame, is turned with the heading. Each frame's share of the turn is made about the foot the
  source stands on (a person turns on the standing foot, which would otherwise slide round the hips), about
  the middle of both feet while both stand and about the root in the air; and the turn goes mostly where one
  foot stands, little while both do (eased as a whole, the shares smoothed over ~0.1 s so that the body's
  turn rate never jumps). Without a frame rate (``fps``) it turns about the root, evenly eased. After the span
  the source goes on turned by the whole turn along the new path: its frames moved rigidly (turned about +Y
  and shifted), each pose the source's;
* **pace** (``factor`` = the speed multiplier; 0 = stop): the motion is re-timed. Over the span it replays the
  source at ``factor`` times its rate, poses and path (linearly interpolated between source frames), the rate
  eased from 1 over the span's first :data:`PACE_EASE_SECONDS` and back to 1 over its last where source frames
  follow: a faster walk takes faster steps along the source's own path, a stop slows to a standstill, holds,
  and walks on. After the span the motion is the source's own frames from the one the replay reached (the
  held rate is rounded so that it reaches a whole frame: 1.5 × over 31 frames is 1.48 ×), so the path and
  the steps go on unbroken. A faster replay that runs past the source's last frame holds it (``short_by``
  says by how much: :func:`pgr2m.pipeline.edit.edit` first makes the source longer, by the model for a source it
  made, otherwise from the source's own frames, :mod:`pgr2m.pipeline.continuation`); a slower one
  leaves the source's last frames past the motion's end. The frame count stays the source's; the notes say
  what was held or left out.

Before the span the motion stays the source exactly. A turn or a pace never slides the body back to where the
source would have been (the feet would skate to get there): the frames after the span follow the edited path.

Conventions: T2M joints (T, 22, 3), metres, Y up. Shapes: T frames, n = b − a span frames.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import T2M
from pgr2m.geometry.time_filters import gaussian_nearest, minimum_nearest
from pgr2m.motion import positions_at
from pgr2m.pipeline.pose_moves import PoseMove

__all__ = ["LOCOMOTION_MOVES", "Carried", "is_locomotion", "locomote", "locomotion_quantity", "standing_feet",
           "heading_deg",
           "heading_rad", "turn_y", "TURN_DEG", "FASTER", "SLOWER", "PACE_EASE_SECONDS"]

LOCOMOTION_MOVES = ("turn", "pace")
#: "turn left": a quarter turn ("slightly" halves it, "more" doubles it: about-face)
TURN_DEG = 90.0
#: "walk faster" → 1.5 × the source's rate ("much" 2 ×, "slightly" 1.25 ×); "walk slower" → 1 / (1 + that)
FASTER = 0.5
SLOWER = 1.0
#: a pace change eases in (and, where source frames follow the span, back out) over this long, as a walker
#: speeds up or slows down over a step or so rather than at once (an even number of frames: see ``_pace``)
PACE_EASE_SECONDS = 0.3


class Carried(NamedTuple):
    """A locomotion move made: the whole motion, and how the frames after the span carry on.

    ``joints`` (T, 22, 3) float64: the source before the span, the move over it, the source carried on after it.
    ``factor``: the pace made where the span is held (a pace's rounded rate; 1 for a turn). ``tail_from``: the
    source frame the span's stop frame shows (a pace with frames after the span; None otherwise).
    ``turned_deg``: the heading change the frames after the span keep (a turn; 0 otherwise). ``held_from``: the
    first frame that holds the source's last frame (a faster pace that runs past it; None otherwise), and
    ``short_by`` how many more source frames the replay would have needed. ``times`` (T,) float64: the source
    frame each frame shows, fractional where the replay falls between two (a pace; None: each its own, a turn)."""

    joints: np.ndarray
    notes: list[str]
    factor: float = 1.0
    tail_from: int | None = None
    turned_deg: float = 0.0
    held_from: int | None = None
    short_by: int = 0
    times: np.ndarray | None = None

    def after(self, stop: int, num_frames: int, more: tuple[int, str] | None = None) -> str:
        """Say what the frames after the span are ("" when the span ends the motion).

        ``more``: where the joints were a longer motion (the source gone on past its end,
        :mod:`pgr2m.pipeline.continuation`), the source's own frame count and what its frames past that are
        (e.g. "the model's continuation of it")."""
        if stop >= num_frames:
            return ""
        own = num_frames if more is None else more[0]
        if self.tail_from is not None:
            first = min(self.tail_from, own - 1)
            last = min(self.tail_from + num_frames - stop, own)
            extra = self.tail_from + num_frames - stop - last
            rest = ("" if extra <= 0 else ", then its last frame held" if more is None else
                    f", then {extra} frames of {more[1]}")
            return (f"frames {stop}:{num_frames} are the source's frames {first}:{last}{rest}"
                    + (" (after the stop)" if self.factor == 0 else f" (the span replayed at {self.factor:.3g}×)"))
        return (f"frames {stop}:{num_frames} are the source's, turned {abs(self.turned_deg):.3g}° "
                f"{'left' if self.turned_deg > 0 else 'right'} along the new path")


def is_locomotion(move: PoseMove) -> bool:
    """Whether ``move`` changes the root's path (a turn or a pace) rather than the pose."""
    return move.kind in LOCOMOTION_MOVES


def turn_y(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Vectors v (n, …, 3) turned about +Y by phi (n,) radians (+Z towards +X for phi > 0)."""
    c = np.cos(phi).reshape((-1,) + (1,) * (v.ndim - 2))
    s = np.sin(phi).reshape((-1,) + (1,) * (v.ndim - 2))
    out = v.copy()
    out[..., 0] = v[..., 0] * c + v[..., 2] * s
    out[..., 2] = -v[..., 0] * s + v[..., 2] * c
    return out


def _ease(x: np.ndarray) -> np.ndarray:
    return x * x * (3.0 - 2.0 * x)


#: a foot joint stands while slower than the first speed along the floor (m/s) and within the first height of
#: its own lowest (m; linear to nothing at the second of each), as a foot that carries the body does
STAND_SPEED_MPS = (0.25, 0.6)
STAND_HEIGHT_M = (0.03, 0.06)
#: a stop holds a pose where both feet stand at least this much (standing_feet's share)
BOTH_FEET_STAND = 0.5
#: a turn's share while both feet stand, against 1 where one does (a person turns little in double support)
BOTH_FEET_SHARE = 0.2
#: ... and while a foot is this close to landing or lifting (s): the other's turn would swing it over the floor
LANDING_S = 0.07
#: the shares are smoothed over this long (Gaussian σ), so the body's turn rate never jumps
SHARE_SMOOTH_S = 0.05
_FEET = (T2M.contact_order[:2], T2M.contact_order[2:])   # T2M (ankle, toe), left then right


def standing_feet(j: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per foot (left, right), how much it stands (n, 2) in [0, 1] and where ((n, 2, 3): its standing joints)."""
    share = np.zeros((j.shape[0], 2))
    where = np.zeros((j.shape[0], 2, 3))
    # heights above the lower foot's (5th percentile): the ankles' and the toes' own, a lifted foot is not low
    low = [min(np.percentile(j[:, foot[i], 1], 5) for foot in _FEET) for i in (0, 1)]
    for f, joints in enumerate(_FEET):
        w = []
        for i, k in enumerate(joints):
            x = j[:, k]
            speed = np.linalg.norm(np.gradient(x[:, [0, 2]], axis=0), axis=-1) * fps
            w.append(_falls(speed, *STAND_SPEED_MPS) * _falls(x[:, 1] - low[i], *STAND_HEIGHT_M))
        a, b = w
        share[:, f] = np.maximum(a, b)
        total = np.maximum(a + b, 1e-9)[:, None]
        where[:, f] = np.where((a + b)[:, None] > 1e-9, (a[:, None] * j[:, joints[0]] + b[:, None] * j[:, joints[1]])
                               / total, 0.5 * (j[:, joints[0]] + j[:, joints[1]]))
    return share, where


def _falls(x: np.ndarray, full: float, none: float) -> np.ndarray:
    return np.clip((none - x) / (none - full), 0.0, 1.0)


def _turn_share(n: int, over: int, share: np.ndarray | None, fps: float | None) -> np.ndarray:
    """(n,) the share of the whole turn made by each of ``n`` frames: 0 → 1 by frame ``over``.

    Eased (a smoothstep); with the feet's standing shares (n, 2) (:func:`standing_feet`, at ``fps``), each step's part
    weighted by the feet the source stands on (1 on one foot or none, :data:`BOTH_FEET_SHARE` on both), the
    weights smoothed over :data:`SHARE_SMOOTH_S`."""
    eased = _ease(np.clip(np.arange(n) / over, 0.0, 1.0))
    if share is None:
        return eased
    r = int(round(LANDING_S * fps))                 # a foot about to land or just lifted counts as standing
    near = -minimum_nearest(-share, 2 * r + 1)                                          # (n, 2) running max
    weight = 1.0 - (1.0 - BOTH_FEET_SHARE) * near[:, 0] * near[:, 1]                    # (n,)
    sigma = SHARE_SMOOTH_S * fps
    if sigma > 0.3:
        weight = gaussian_nearest(weight, sigma, truncate=3.0)
    step = np.diff(eased) * 0.5 * (weight[1:] + weight[:-1])                           # (n − 1,)
    if step.sum() <= 0:
        return eased
    return np.concatenate([[0.0], np.cumsum(step) / step.sum()])


def _pivots(rest: np.ndarray, standing: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """(n, 3) the point each step k (frame k − 1 → k) of a turn turns about: the standing foot at k − 1.

    Between the feet by how much each stands (``standing``: :func:`standing_feet` of ``rest``), the root where neither
    does (in the air); row 0 is unused. Without: the root's previous position (the body turned about its root)."""
    prev = np.concatenate([rest[:1], rest[:-1]])                                        # (n, 22, 3): frame k − 1
    if standing is None:
        return prev[:, 0].copy()
    share, where = standing
    share = np.concatenate([share[:1], share[:-1]])
    where = np.concatenate([where[:1], where[:-1]])
    air = (1.0 - share[:, 0]) * (1.0 - share[:, 1])
    total = share[:, 0] + share[:, 1] + air
    return (share[:, :1] * where[:, 0] + share[:, 1:] * where[:, 1] + air[:, None] * prev[:, 0]) / total[:, None]


def _stop_ease(j: np.ndarray, start: int, ease: int, cap: int, fps: float) -> int:
    """Return the frames (even) a stop eases to a standstill over, so that the pose it holds stands on both feet.

    A stop at ``start`` over e frames holds the source's frame start + e / 2; held mid-stride it stood frozen on
    one leg, the other foot up to 9 cm in the air (4 of 6 walks, an audit). Of e from half to four times
    ``ease`` (at most ``cap``), the one nearest ``ease`` whose held frame has both feet standing
    (:func:`standing_feet`, each at least :data:`BOTH_FEET_STAND`), else the one whose feet stand most, else
    ``ease`` (a source that never stands on both feet there)."""
    lo, hi = max(2, ease // 2 // 2 * 2), min(4 * ease, cap) // 2 * 2
    if hi < lo or j.shape[0] - start < 3:
        return ease
    share = standing_feet(j[start:start + hi // 2 + 2], fps)[0].min(axis=1)         # both feet: the lesser
    cands = list(range(lo, hi + 1, 2))
    score = [float(share[e // 2]) for e in cands]
    good = [e for e, sc in zip(cands, score, strict=True) if sc >= BOTH_FEET_STAND]
    if good:
        return min(good, key=lambda e: (abs(e - ease), e))
    best = max(score)
    if best <= 0.0:
        return ease                                   # the source never stands on both feet near here
    return min((e for e, sc in zip(cands, score, strict=True) if sc == best), key=lambda e: (abs(e - ease), e))


def _pace(j: np.ndarray, start: int, stop: int, factor: float, ease: int, t: int,
          ease_in: int | None = None) -> Carried:
    """Re-time ``j`` (≥ t, 22, 3) from ``start``: ``factor`` × its rate over [start, stop), eased, then 1 again.

    The result has ``t`` frames; the replay may use all of ``j``'s frames (a source continued past its end).

    Each step k of the span (frame start + k → start + k + 1) advances the source's time by
    r_k = 1 + (factor − 1)·w_k, w_k rising 0 → 1 over ``ease`` steps (sampled at step midpoints, a smoothstep:
    the ramp sums to exactly ease / 2) and falling back where the span has frames after it. The held rate is
    then rounded so that the time at ``stop`` is a whole frame, whose source frames follow one for one."""
    last, n = j.shape[0] - 1, stop - start
    tail = stop < t
    half = ease // 2 * 2                                        # even: the ramps sum to whole frames
    cap_in = (n // 2 if tail else n) // 2 * 2
    e_in = (min(half, cap_in) if ease_in is None else min(ease_in, cap_in)) if start > 0 else 0
    e_out = min(half, n // 2 // 2 * 2) if tail else 0
    w = np.ones(n)
    if e_in:
        w[:e_in] = _ease((np.arange(e_in) + 0.5) / e_in)
    if e_out:
        w[n - e_out:] = _ease((e_out - np.arange(e_out) - 0.5) / e_out)
    notes: list[str] = []
    made, tail_from = float(factor), None
    if tail:
        total = int(round(w.sum()))                             # n − (e_in + e_out) / 2, exactly
        extra = int(round((factor - 1.0) * total))
        made = 1.0 + extra / total if total else 1.0
        tail_from = start + n + extra
    rate = 1.0 + (made - 1.0) * w                                # (n,) source frames per frame
    times = np.concatenate([[float(start)], start + np.cumsum(rate)[:-1]])              # frames start … stop − 1
    if tail:
        times = np.concatenate([times, tail_from + np.arange(t - stop, dtype=np.float64)])
    out = j[:t].copy()
    out[start:] = positions_at(j, np.minimum(times, last))
    if tail:                                                    # the tail's times are whole: the source's frames
        held = np.clip(np.arange(tail_from, tail_from + t - stop), 0, last)
        out[stop:] = j[held]
    over = times > last
    held_from = start + int(np.argmax(over)) if over.any() else None
    short_by = int(np.ceil(times.max() - last - 1e-9)) if over.any() else 0
    if held_from is not None:
        notes.append(f"at {made:.3g}× the motion runs past the source's last frame from frame {held_from}; it "
                     "holds that frame (give a longer source motion to keep walking)")
    if tail and tail_from + (t - stop) <= last:
        pace = "stopped, the source does not go on: its" if made == 0 else f"at {made:.3g}×, the source's"
        notes.append(f"{pace} last {last + 1 - tail_from - (t - stop)} frames fall past the motion's end")
    shown = np.arange(t, dtype=np.float64)
    shown[start:] = np.minimum(times, last)
    return Carried(out, notes, made, tail_from, 0.0, held_from, short_by, shown)


def locomote(joints: np.ndarray, start: int, stop: int, move: PoseMove, ease: int = 0,
             frames: int | None = None, fps: float | None = None) -> Carried:
    """Make ``move`` from frame ``start`` of ``joints`` (T, 22, 3) over the span [start, stop), carried on after.

    ``ease``: the frames a pace eases in and out over (module docstring). ``frames``: the result's frame count
    (default T); ``joints`` may run longer — a source continued past its end — and a pace replays into those
    frames. ``fps``: the motion's rate, which a turn needs to find the feet the source stands on (None: it turns
    about the root). Returns the whole motion (``frames``, 22, 3) float64 with how the frames after the span
    carry on (:class:`Carried`)."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise InputError(f"locomotion moves need T2M joints (T, 22, 3); got shape {j.shape}")
    t, n = (j.shape[0] if frames is None else int(frames)), stop - start
    if not 0 <= start < stop <= t <= j.shape[0]:
        raise InputError(f"frames {start}:{stop} are not a span inside the motion's {t} frames")
    if move.kind == "turn":
        if move.side not in ("left", "right"):
            raise InputError(f"a turn needs side left or right; got {move.side!r}")
        sign = 1.0 if move.side == "left" else -1.0
        rest = j[start:t]                                                                         # (T − a, 22, 3)
        standing = standing_feet(rest, fps) if fps is not None and rest.shape[0] >= 3 else None       # (once)
        phi = sign * np.radians(move.degrees) * _turn_share(rest.shape[0], max((n - 1) // 2, 1),
                                                            None if standing is None else standing[0], fps)
        pivot = _pivots(rest, standing) * np.array([1.0, 0.0, 1.0])  # (T − a, 3): step k turns about pivot[k]
        # frame k is R(φ_k)·x + c_k; a point still in the source from k − 1 to k stays still when
        # c_k = c_{k−1} + (R(φ_{k−1}) − R(φ_k))·pivot_k (about the root, pivot_k = root_{k−1}: its old path)
        steps = turn_y(pivot[1:], phi[:-1]) - turn_y(pivot[1:], phi[1:])                        # (T − a − 1, 3)
        shift = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])                   # (T − a, 3)
        out = j[:t].copy()
        out[start:] = turn_y(rest, phi) + shift[:, None]
        return Carried(out, [], 1.0, None, float(np.degrees(phi[min(n, t - start) - 1])) if stop < t else 0.0)
    if move.kind == "pace":
        ease_in = None
        if float(move.factor) == 0.0 and fps is not None and start > 0:          # a stop: on both feet
            ease_in = _stop_ease(j, start, ease // 2 * 2, ((n // 2 if stop < t else n) // 2 * 2), fps)
        return _pace(j, start, stop, float(move.factor), ease, t, ease_in)
    raise InputError(f"locomotion move {move.kind!r} is unknown; expected one of {list(LOCOMOTION_MOVES)}")


def heading_rad(j: np.ndarray) -> np.ndarray:
    """(n,) the facing direction of T2M joints (n, 22, 3) about +Y in radians (0 = +Z, π/2 = +X), in (−π, π]."""
    across = (j[:, 1] - j[:, 2]) + (j[:, 16] - j[:, 17])            # right → left, hips + shoulders
    return np.arctan2(-across[:, 2], across[:, 0])                  # forward = (−across_z, across_x)


def heading_deg(j: np.ndarray) -> np.ndarray:
    """(n,) the facing direction about +Y in degrees (0 = +Z, 90 = +X), unwrapped over the frames."""
    return np.degrees(np.unwrap(heading_rad(j)))


def locomotion_quantity(move: PoseMove) -> tuple[str, str, Callable[[np.ndarray, np.ndarray], float]]:
    """Return what a locomotion move changes: (what, unit, f(joints, reference) → one number), joints (n, 22, 3).

    That is a turn's heading relative to ``reference`` (the source, wrapped to ±180°) over the last quarter of
    the frames (a turn is made over the span's first half, then held), a pace's root travel (path length along
    the floor over the frames)."""
    if move.kind == "turn":
        asked = (1.0 if move.side == "left" else -1.0) * float(move.degrees)

        def turned(x: np.ndarray, ref: np.ndarray) -> float:
            # where the turn has been made (the last quarter), as an angle (its circular mean) written nearest the
            # turn asked: about ±180° the headings wrap, and a half turn made was read as −20° (an audit)
            d = np.radians(heading_deg(x) - heading_deg(ref))[-max(x.shape[0] // 4, 1):]
            mean = float(np.degrees(np.arctan2(np.sin(d).mean(), np.cos(d).mean())))
            near = asked + (mean - asked + 180.0) % 360.0 - 180.0
            # half a turn from the asked one either way (none made, of a half turn asked): the one nearer none
            return min((near, near + 360.0, near - 360.0), key=lambda c: (round(abs(c - asked), 6), abs(c)))
        return "heading turned from the source's", "deg", turned
    if move.kind == "pace":
        def travel(x: np.ndarray, ref: np.ndarray) -> float:
            return float(np.linalg.norm(np.diff(x[:, 0], axis=0)[:, [0, 2]], axis=-1).sum())
        return "root travel", "m", travel
    raise KeyError(move.kind)
