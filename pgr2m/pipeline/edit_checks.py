"""What an edit says of its result where the blends and the asked change look right but the body does not.

The seams are measured where the edit is blended in (:mod:`.edit_seams`) and each change where it is held
(:mod:`.edit_effects`); these look at the whole span as an animator would: a joint that snaps between two frames
(:func:`pop`), both feet off the floor where the source stands (:func:`afloat`), a stop held mid-stride
(:func:`stop_in_the_air`). Each returns the note to add, or None. Positions (T, J, 3) in metres; T2M joints
where it says so.
"""

from __future__ import annotations

import numpy as np

from pgr2m.pipeline.limbs import LEGS

__all__ = ["pop", "afloat", "last_held", "stop_in_the_air", "POP_SHARE", "DOWN_M", "AFLOAT_FRAMES", "STOP_UP_M"]


#: a joint inside the span this much faster than the motion's own peak (× the pace asked) is said to pop
POP_SHARE = 1.25


def pop(out: np.ndarray, a: int, b: int, fps: float, limit: float, names) -> str | None:
    """Say where a joint inside the span [a, b) of ``out`` (T, J, 3) moves faster than the motion ever does.

    The seams are checked where the blends are; a leg move made frame by frame can still snap inside the held
    frames (a straightened swinging knee 134° → 175° → 144°, its ankle at 10.7 m/s where the take's fastest joint
    moves at 4.1; an audit), which the report did not say."""
    from pgr2m.pipeline.edit_seams import joint_speeds

    lo, hi = max(a - 1, 0), min(b + 1, out.shape[0])
    if hi - lo < 2 or limit <= 0:
        return None
    v = joint_speeds(out[lo:hi], fps)                                   # (n − 1, J)
    if v.max() <= POP_SHARE * limit:
        return None
    f, j = np.unravel_index(int(v.argmax()), v.shape)
    return (f"inside the span the {names[j]} moves at {v.max():.1f} m/s between frames {lo + f} and {lo + f + 1}, "
            f"faster than the motion's own fastest joint ({limit:.1f} m/s): the edit snaps there ("
            "a smaller change may not)")


#: a foot is down where one of its joints (ankle, toe) is within this of the lowest the source's goes (m) …
DOWN_M = 0.03
#: … and frames of the span with neither foot down, where the source has one, are said from this many in a row on
AFLOAT_FRAMES = 3


def afloat(out: np.ndarray, source: np.ndarray, a: int, b: int) -> str | None:
    """Say where the edit has both feet off the floor in [a, b) while the source stands on one (T2M joints).

    "lift the left foot" on a walking take held the foot up while the other leg kept stepping: the body in the
    air, no foot down, for 20 of 90 frames (23 of 100 on a punch; an audit), and the report said "reached 100 %"."""
    if out.shape[1:] != (22, 3) or b - a < AFLOAT_FRAMES:
        return None
    feet = [LEGS[side][2:] for side in ("left", "right")]            # (ankle, toe) each
    low = {k: float(source[:, k, 1].min()) for f in feet for k in f}

    def down(x: np.ndarray) -> np.ndarray:
        return np.stack([np.any([x[a:b, k, 1] <= low[k] + DOWN_M for k in f], axis=0) for f in feet]).any(0)

    afloat = ~down(out) & down(source)
    edges = np.diff(np.r_[0, afloat.astype(np.int8), 0])
    longest = int((np.flatnonzero(edges < 0) - np.flatnonzero(edges > 0)).max(initial=0))
    if longest < AFLOAT_FRAMES:                       # a frame or two at the edge of a foot's height: not said
        return None
    where = np.flatnonzero(afloat) + a
    return (f"both feet are off the floor in {int(afloat.sum())} frames of the span ({where[0]}–{where[-1]}) where "
            "the source stands on one: the body is in the air there (the other leg steps on as the source's does)")


def last_held(weights: np.ndarray, a: int, b: int) -> int:
    """Return the last frame of [a, b) where the edit is held (its weight 1; else the fullest)."""
    w = weights[a:b]
    return a + int(np.flatnonzero(w >= w.max())[-1])


def stop_in_the_air(out: np.ndarray, source: np.ndarray, f: int) -> str | None:
    """Say where a stop holds a pose with a foot off the floor (at its held frame ``f``, T2M joints).

    A stop holds the source's pose where it stands on both feet; a run never does, and "stop" on one held the
    runner mid-stride, a foot 34 cm up, with nothing said (an audit)."""
    if out.shape[1:] != (22, 3):
        return None
    up = {side: min(float(out[f, k, 1] - source[:, k, 1].min()) for k in LEGS[side][2:])   # ankle, toe
          for side in ("left", "right")}
    side = max(up, key=up.get)
    if up[side] <= STOP_UP_M:
        return None
    return (f"the stop holds a pose with the {side} foot {100 * up[side]:.0f} cm off the floor: the source stands on "
            "both feet nowhere near the span (a run's stride is held as it is)")


#: a stop's held pose with a foot this far (m) above the lowest the source's goes is said
STOP_UP_M = 0.05
