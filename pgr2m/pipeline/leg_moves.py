"""Leg moves: a crouch, one knee bent or straightened, the feet apart or together — the feet kept where they stand.

A leg moved as an arm is — its shin turned, its ankle put out sideways — takes a foot the body stands on with it:
it slid, went under the floor, or left the floor with the body floating over both feet. These moves find where
each foot stands (:func:`stance`, by its height, a pivoting toe still standing) and keep it there: the body
rises or sinks over a standing leg, a heel lifts about the toe, a foot's sideways move is held from its stance's
first frame to its last. docs/editing.md has what each does and what was measured.

Conventions: T2M joints (T, 22, 3), metres, Y up; angles in degrees; bone lengths are kept. Shapes: T frames.
"""

from __future__ import annotations

import numpy as np

from pgr2m.cleanup.contacts import contact_runs
from pgr2m.geometry.rotations_np import qbetween, qrot
from pgr2m.pipeline.limbs import LEGS, UPPER, bend_limb, knee_deg, outward, reach_to, unit

__all__ = ["crouch", "one_knee", "feet_pair", "stance", "STRAIGHT_KNEE_DEG", "MIN_KNEE_DEG", "FEET_STEP_M"]

STRAIGHT_KNEE_DEG = 175.0  # "straighten the knee" opens it this far
STANCE_FROM_M = 0.02        # a foot within this of its lowest height stands on the floor (fully) …
STANCE_TO_M = 0.04          # … and one this far above it swings (in between: partly)
STANCE_PIVOT_M = 0.06       # … unless its ball is still under this and within PIVOT_M of where it stood
PIVOT_M = 0.01              # (fully; partly up to twice that)
MIN_CLEAR_KNEE_DEG = 90.0   # a knee bends back to lift a foot clear of the floor, not below this or the source's
MIN_KNEE_DEG = 40.0       # a crouch stops here
FEET_STEP_M = 0.15        # "feet apart": each foot moves out this much (× factor)
BOTH_FEET_S = 0.4         # standing on both feet this long, a knee bent lifts its heel (shorter: the body sinks)
HIKE_MAX_DEG = 10.0       # … and a knee straightened hikes its hip, the pelvis rolled about the other hip this far
REACH_STRETCH = 0.995     # feet apart/together: a standing leg reaches its foot's new place at most this straight
SINK_SMOOTH_S = 0.1       # … and the body's sink for it is smoothed over this on each side


def _chord(l1: np.ndarray, l2: np.ndarray, knee: np.ndarray) -> np.ndarray:
    """(T,) hip → ankle distance of a leg of thigh ``l1`` and shin ``l2`` with its knee at ``knee`` radians."""
    return np.sqrt(l1 ** 2 + l2 ** 2 - 2 * l1 * l2 * np.cos(knee))


def crouch(joints: np.ndarray, target_deg) -> np.ndarray:
    """Both knees to ``target_deg(current)`` by lowering (or raising) the pelvis and all above it, feet kept."""
    drops, bones = [], {}
    for side in ("left", "right"):
        h, k, a, _ = LEGS[side]
        l1 = np.linalg.norm(joints[:, k] - joints[:, h], axis=-1)
        l2 = np.linalg.norm(joints[:, a] - joints[:, k], axis=-1)
        bones[side] = (l1, l2)
        new = np.radians(np.clip(target_deg(knee_deg(joints, side)), MIN_KNEE_DEG, 179.0))
        drops.append(np.linalg.norm(joints[:, a] - joints[:, h], axis=-1) - _chord(l1, l2, new))
    out = joints.copy()
    above = [0, 1, 2, *UPPER]
    out[:, above, 1] -= np.mean(drops, axis=0)[:, None]
    for side in ("left", "right"):
        h, k, a, foot = LEGS[side]
        out = reach_to(out, side, joints[:, a], chain=(h, k, a), carry=(foot,), lengths=bones[side])
    return out


def stance(joints: np.ndarray, side: str, ground: float) -> np.ndarray:
    """(T,) how much the ``side`` foot stands: 1 with its heel or ball at its lowest height, 0 well above it.

    A ball that rose a little but stays where it stood (a toe-off's pivot, within :data:`PIVOT_M` of its place
    at the last frame it fully stood, under :data:`STANCE_PIVOT_M` up) still stands: counted by height alone,
    the model's walks lifted their toes two frames early (0.3–0.7 m/s where the source still stood on them)."""
    _, _, a, foot = LEGS[side]
    heel = joints[:, a, 1] - joints[:, a, 1].min()
    ball = joints[:, foot, 1] - ground
    w = np.clip((STANCE_TO_M - np.minimum(heel, ball)) / (STANCE_TO_M - STANCE_FROM_M), 0.0, 1.0)
    place = None
    for t in range(w.shape[0]):
        if w[t] >= 1.0:
            place = joints[t, foot, [0, 2]]
        elif place is not None and ball[t] < STANCE_PIVOT_M:
            off = float(np.linalg.norm(joints[t, foot, [0, 2]] - place))
            w[t] = max(w[t], float(np.clip((2 * PIVOT_M - off) / PIVOT_M, 0.0, 1.0)))
        else:
            place = None
    if w.shape[0] >= 3:                                       # a little smoothing: no one-frame flicker
        w = np.convolve(np.pad(w, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    return w


def _raise_to_reach(hip: np.ndarray, ankle: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """(T,) the rise r (negative: a drop) of ``hip`` after which |hip + r·up − ankle| = ``reach``.

    0 where no vertical move reaches it (the ankle farther off to the side than ``reach``)."""
    d = hip - ankle
    disc = d[:, 1] ** 2 - (d ** 2).sum(-1) + reach ** 2
    return np.where(disc >= 0, -d[:, 1] + np.sqrt(np.maximum(disc, 0.0)), 0.0)


def _heel_lift(hip: np.ndarray, ankle: np.ndarray, ball: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """(T, 3) the ankle turned about the planted ``ball`` until it is ``reach`` from ``hip``: the heel lifted.

    The ankle keeps its distance to the ball; of the circle of such places, the nearest to where it is. Where
    no place is that near the hip, the nearest the foot allows (the ankle on the line from the ball to the hip)."""
    foot_len = np.linalg.norm(ankle - ball, axis=-1)
    d_vec = ball - hip
    d = np.maximum(np.linalg.norm(d_vec, axis=-1), 1e-9)
    u = d_vec / d[:, None]                                            # hip → ball
    r = np.clip(reach, np.abs(d - foot_len) + 1e-6, d + foot_len - 1e-6)
    x = (r ** 2 - foot_len ** 2 + d ** 2) / (2 * d)                 # along u, from the hip: the circle's centre
    radius = np.sqrt(np.maximum(r ** 2 - x ** 2, 0.0))
    centre = hip + x[:, None] * u
    off = ankle - centre
    off = off - (off * u).sum(-1, keepdims=True) * u
    return centre + radius[:, None] * unit(off)


def _sustained(w: np.ndarray, fps: float) -> np.ndarray:
    """``w`` (T,) where its runs over 0.5 last at least :data:`BOTH_FEET_S`, eased in and out over a third of that.

    A walk stands on both feet for a few frames at each step; a heel lifted there and dropped again moved the
    ankle at 0.5–1 m/s. Only a stance on both feet that lasts is one to lift a heel in."""
    keep = np.zeros(w.shape[0])
    for r0, r1 in contact_runs(w > 0.5):
        if (r1 - r0) >= BOTH_FEET_S * fps:
            keep[r0:r1] = 1.0
    ease = max(int(round(BOTH_FEET_S * fps / 3)), 1)
    if keep.any() and w.shape[0] > 1:
        kernel = np.ones(2 * ease + 1) / (2 * ease + 1)
        keep = np.convolve(np.pad(keep, ease, mode="edge"), kernel, mode="valid")
    return np.minimum(keep, w)


def one_knee(joints: np.ndarray, side: str, target_deg: np.ndarray, fps: float = 20.0) -> np.ndarray:
    """One knee to ``target_deg`` (T,), the leg on the floor where it stood, a swinging one above it.

    Turning the shin alone, a straightened standing leg reached through the floor and its foot moved forwards
    (a walk's right foot 6.6 cm under it; the clean-up then bent the knee back, to 31 % of the way), and a bent
    one lifted its foot off the floor behind, the body floating up to 12 cm over both feet. Where the foot stands
    (by its height: :func:`stance`) and the other does not, the pelvis and all above it rise, or sink, until
    the leg reaches its planted ankle at the new angle, and the leg is solved onto that ankle; a rise goes only
    as far as the other leg, where it stands too, reaches its own foot. Standing on both feet, a straightening hikes
    the hip instead (:func:`_hip_hike`; rising there straightened the other knee as much), and a bend lifts the
    heel about the toe instead (sinking the body there bent the other knee as much: "bend the right knee" of a
    figure standing still was a crouch). Where the foot swings its shin turns, bent back just enough to keep the
    foot above the floor (the lowest the source's ankle and ball go) where the longer leg would reach under it.
    In between each bone's direction is blended (blending the ankles would bend the knee). The other leg keeps
    its planted foot where it stands and moves with the body where it swings. The bone lengths stay."""
    h, k, a, foot = LEGS[side]
    other_side = "right" if side == "left" else "left"
    oh, ok, oa, ofoot = LEGS[other_side]
    ground = float(joints[:, [7, 8, 10, 11], 1].min())
    l1 = np.linalg.norm(joints[:, k] - joints[:, h], axis=-1)
    l2 = np.linalg.norm(joints[:, a] - joints[:, k], axis=-1)
    stand, other = stance(joints, side, ground), stance(joints, other_side, ground)
    reach = _chord(l1, l2, np.radians(target_deg))
    need = _raise_to_reach(joints[:, h], joints[:, a], reach)          # > 0 straightens, < 0 bends
    o1 = np.linalg.norm(joints[:, ok] - joints[:, oh], axis=-1)
    o2 = np.linalg.norm(joints[:, oa] - joints[:, ok], axis=-1)
    room = _raise_to_reach(joints[:, oh], joints[:, oa], (o1 + o2) * 0.995)   # the other leg at full stretch
    both = _sustained(stand * other, fps)                               # standing on both feet, and for a while
    # straightening there, the hip hikes (the pelvis rolls about the other hip) as far as HIKE_MAX_DEG takes it,
    # so the other knee keeps its angle; what is left the body rises by, as far as the other leg reaches
    width = np.linalg.norm(joints[:, h] - joints[:, oh], axis=-1)
    hike = np.where(need > 0, both * np.minimum(need, width * np.sin(np.radians(HIKE_MAX_DEG))), 0.0)
    full = np.where(need > 0, np.minimum(need - hike, np.maximum(room, 0.0) + (1.0 - other)), need * (1.0 - both))
    rise, hike = stand * full, stand * hike
    out = joints.copy()
    out[:, [0, 1, 2, *UPPER], 1] += rise[:, None]
    out = _hip_hike(out, side, hike)
    swung = bend_limb(out, (h, k, a), target_deg, carry=(foot,), backwards=True)
    # a foot leaving the floor while the body has not yet sunk all the way: its ankle that much higher, so the
    # knee is at its new angle there too
    lifted = joints[:, a] + np.maximum(rise - full, 0.0)[:, None] * np.array([0.0, 1.0, 0.0])
    planted = reach_to(out, side, lifted, chain=(h, k, a), carry=(foot,), lengths=(l1, l2))
    heel_ankle = _heel_lift(out[:, h], joints[:, a], joints[:, foot], reach)
    heel = reach_to(out, side, heel_ankle, chain=(h, k, a), lengths=(l1, l2))
    heel[:, foot] = joints[:, foot]
    on_both = np.where(need < 0, np.minimum(both, stand), 0.0)        # a bend standing on both feet: the heel
    parts = ((1.0 - stand, swung), (stand - on_both, planted), (on_both, heel))
    thigh = unit(sum(w[:, None] * unit(x[:, k] - out[:, h]) for w, x in parts))
    shin = unit(sum(w[:, None] * unit(x[:, a] - x[:, k]) for w, x in parts))
    toe = sum(w[:, None] * (x[:, foot] - x[:, a]) for w, x in parts)
    out[:, k] = out[:, h] + l1[:, None] * thigh
    out[:, a] = out[:, k] + l2[:, None] * shin
    out[:, foot] = out[:, a] + np.linalg.norm(joints[:, foot] - joints[:, a], axis=-1)[:, None] * unit(toe)
    out = _clear_floor(out, side, joints)
    # the other foot: kept where it stands, carried with the body where it swings (no lower than it goes)
    shift = (1.0 - other) * rise
    goal = joints[:, oa] + shift[:, None] * np.array([0.0, 1.0, 0.0])
    floor_y = np.maximum(joints[:, oa, 1].min(),                       # the ankle, and the ball it carries
                         joints[:, ofoot, 1].min() - (joints[:, ofoot, 1] - joints[:, oa, 1]))
    goal[:, 1] = np.where(shift < 0, np.maximum(goal[:, 1], np.minimum(floor_y, joints[:, oa, 1])), goal[:, 1])
    kept = reach_to(out, other_side, goal, chain=(oh, ok, oa), carry=(ofoot,), lengths=(o1, o2))
    moved = (np.abs(rise) > 1e-9) | (hike > 1e-9)
    return np.where(moved[:, None, None], kept, out)                    # where the body stays, so does that leg


def _hip_hike(joints: np.ndarray, side: str, hike: np.ndarray) -> np.ndarray:
    """Raise the ``side`` hip by ``hike`` (T,) metres, rolling the pelvis about the other hip; the trunk stays upright.

    The pelvis and both hips turn as one (about the axis across the hip line and the vertical, through the
    other hip); spine1 and all above it move with the pelvis without turning, so every bone keeps its length."""
    h, oh = LEGS[side][0], LEGS["right" if side == "left" else "left"][0]
    if not np.any(hike > 1e-9):
        return joints
    v = joints[:, h] - joints[:, oh]                                   # (T, 3) the other hip → this hip
    length = np.linalg.norm(v, axis=-1)
    flat = v * np.array([1.0, 0.0, 1.0])
    new_y = np.clip(v[:, 1] + hike, -length, length)
    w = flat * (np.sqrt(np.maximum(length ** 2 - new_y ** 2, 0.0)) / np.maximum(np.linalg.norm(flat, axis=-1),
                                                                                   1e-9))[:, None]
    w[:, 1] = new_y
    turn = qbetween(v, w)                                              # (T, 4) the roll, about the other hip
    out = joints.copy()
    for j in (0, 1, 2):
        out[:, j] = joints[:, oh] + qrot(turn, joints[:, j] - joints[:, oh])
    out[:, list(UPPER)] += (out[:, 0] - joints[:, 0])[:, None]
    return out


def _clear_floor(out: np.ndarray, side: str, source: np.ndarray) -> np.ndarray:
    """Bend the ``side`` knee back, each frame as little as lifts the foot clear of the floor.

    Clear: its ankle and ball no lower than the lowest they go in ``source``. A swinging straight leg is longer
    than the hip is high; swinging it out about the hip instead (circumduction) moved a foot that was leaving
    the floor 13 cm sideways for each centimetre gained, and a few degrees at the knee lift it as much."""
    h, k, a, foot = LEGS[side]
    lows = np.array([source[:, a, 1].min(), source[:, foot, 1].min()]) - 1e-4
    now = knee_deg(out, side)
    least = np.maximum(knee_deg(source, side), MIN_CLEAR_KNEE_DEG)     # never bent further than the source
    todo = ~(out[:, [a, foot], 1] >= lows).all(-1)
    for deg in np.arange(STRAIGHT_KNEE_DEG - 1.0, least.min() - 1.0, -1.0):
        if not todo.any():
            break
        bent = bend_limb(out, (h, k, a), np.minimum(now, np.maximum(deg, least)), carry=(foot,), backwards=True)
        ok = todo & (bent[:, [a, foot], 1] >= lows).all(-1)
        out = np.where(ok[:, None, None], bent, out)
        todo &= ~ok
    if todo.any():                                    # as near as the source's own angle lets it
        out = np.where(todo[:, None, None], bend_limb(out, (h, k, a), np.minimum(now, least), carry=(foot,),
                                                      backwards=True), out)
    return out


def _held_while_standing(offset: np.ndarray, stand: np.ndarray) -> np.ndarray:
    """Hold a foot's ``offset`` (T, 3) at its value where each stance (``stand`` (T,) bool) begins.

    Between stances it goes linearly from one stance's to the next's; before the first and after the last it
    stays at theirs. No stance: the offset as it is."""
    runs = contact_runs(stand)
    if not runs:
        return offset
    frames, values = [], []
    for r0, r1 in runs:
        frames += [r0, r1 - 1]
        values += [offset[r0], offset[r0]]
    frames, values = np.asarray(frames, dtype=np.float64), np.asarray(values)
    t = np.arange(offset.shape[0], dtype=np.float64)
    return np.stack([np.interp(t, frames, values[:, c]) for c in range(3)], axis=-1)


def feet_pair(joints: np.ndarray, together: bool, factor: float, fps: float = 20.0) -> np.ndarray:
    """Both ankles (feet carried) moved sideways: out by ``FEET_STEP_M`` × factor, or in to 0.1 m apart.

    Sideways is the shoulder line's, which turns with the trunk at every step (±10° in a dash): taken frame by
    frame, a standing foot's new place swept along the floor with it (a dash's toes at 0.27 m/s where the take
    stands on them, against its own 0.03). Each foot's move is held from the frame its stance begins to its end.

    A straight standing leg does not reach a foot moved out: it stopped short, and the foot hung in the air (a
    Bandai Namco goodbye's feet 1.9–2.8 cm up through the whole span, an audit). So the body sinks as far as a
    standing foot's new place needs (its leg at :data:`REACH_STRETCH` of its length), weighted by how much that
    foot stands, and smoothed over :data:`SINK_SMOOTH_S` on each side, never below what a frame needs (a sink
    that followed each step's stance bobbed a walk's pelvis, 5.0 → 12.7 m/s² at its peak); a swinging foot goes
    as near as its leg reaches."""
    lat = outward(joints, "left")
    gap = ((joints[:, 7] - joints[:, 8]) * lat).sum(-1, keepdims=True)
    step = -np.maximum((gap - 0.1) / 2, 0.0) if together else np.full_like(gap, FEET_STEP_M * factor)
    ground = float(joints[:, [7, 8, 10, 11], 1].min())
    goals, bones, sink = {}, {}, np.zeros(joints.shape[0])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        h, k, a, _ = LEGS[side]
        stand = stance(joints, side, ground)
        goals[side] = joints[:, a] + _held_while_standing(sign * step * lat, stand >= 0.5)
        bones[side] = (np.linalg.norm(joints[:, k] - joints[:, h], axis=-1),
                       np.linalg.norm(joints[:, a] - joints[:, k], axis=-1))
        reach = REACH_STRETCH * (bones[side][0] + bones[side][1])
        short = np.linalg.norm(goals[side] - joints[:, h], axis=-1) > reach
        rise = _raise_to_reach(joints[:, h], goals[side], reach)
        sink = np.maximum(sink, np.where(short, stand * np.maximum(-rise, 0.0), 0.0))
    out = joints.copy()
    out[:, [0, 1, 2, *UPPER], 1] -= _smooth_above(sink, max(int(round(SINK_SMOOTH_S * fps)), 1))[:, None]
    for side in ("left", "right"):
        h, k, a, foot = LEGS[side]
        out = reach_to(out, side, goals[side], chain=(h, k, a), carry=(foot,), lengths=bones[side])
    return out


def _smooth_above(x: np.ndarray, r: int) -> np.ndarray:
    """Return ``x`` (T,) smoothed and nowhere below it.

    Its running maximum over ±2r frames, then two running means over ±r (each mean's window lies inside the
    maximum's window of every frame it covers)."""
    if not np.any(x > 0):
        return x
    from numpy.lib.stride_tricks import sliding_window_view

    y = sliding_window_view(np.pad(x, 2 * r, mode="edge"), 4 * r + 1).max(-1)
    for _ in range(2):
        y = sliding_window_view(np.pad(y, r, mode="edge"), 2 * r + 1).mean(-1)
    return y
