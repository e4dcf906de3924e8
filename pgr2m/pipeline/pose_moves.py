"""Pose moves: the instruction rules of editing, made on the body and read back as pose codes.

Arms (up, down, elbow bend / straight, hands in / out / together / apart by two-bone IK), legs (crouch, stand
up, one knee, foot up, feet apart / together) and trunk (lean forward, upright). A pose code alone is a weak
lever: "raise the left arm" written as *left hand above the shoulder* leaves the 20-odd other categories that
involve the left arm (elbow angle, hand distances, relative positions, segment orientations) saying the arm
hangs, and the decoder, trained on consistent codes, barely moves it (the default model lifted the wrist 2 cm
that way). A :class:`PoseMove` instead moves the body in a copy of the source joints, parses the moved joints,
and takes the codes of **every category whose joints include a moved one** (:func:`moved_categories`), frame by
frame. Everything else keeps the source's codes. Measured on the default model ("a person walks forward", seed
0, frames 20:60): the left wrist rises 0.45 m on average instead of 0.02 m (tests/pipeline/test_default_model.py);
docs/editing.md has the vocabulary and how far each move carries through the decoder.

Conventions: T2M joints (T, 22, 3), metres, Y up, the character's left at its +X when it faces +Z; moves keep
the bone lengths of each frame. Angles in degrees. Shapes: T frames, C = 70 categories.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from pgr2m.cleanup.contacts import contact_runs
from pgr2m.errors import InputError
from pgr2m.geometry.limb_ik import two_bone_ik
from pgr2m.geometry.rotations_np import axis_angle_to_quat, qrot
from pgr2m.posecodes import CATEGORIES, parse
from pgr2m.posecodes.tables import JOINTS27

__all__ = ["PoseMove", "POSE_MOVES", "PAIR_MOVES", "move_joints", "bend_limb", "moved_categories",
           "pose_move_bins"]

_J = {n: i for i, n in enumerate(JOINTS27)}
#: joints (27-joint indices) that a move of one arm displaces: elbow, wrist and the derived hand points
_ARM = {side: {_J[f"{side}_elbow"], _J[f"{side}_wrist"], _J[f"{side}_middle2"], _J[f"{side}_hand"]}
        for side in ("left", "right")}
_FOREARM = {side: _ARM[side] - {_J[f"{side}_elbow"]} for side in ("left", "right")}

# a raised arm leans this far out from vertical (clear of the head) and a hanging one (clear of the hip), both
# under the parser's 10° "vertical" threshold for segment orientation, so the arm codes say "vertical"
RAISED_OUTWARD_DEG = 8.0
HANGING_OUTWARD_DEG = 6.0
MIN_ELBOW_DEG = 10.0         # bending stops here (the parser's first angle bin)


#: moves of both sides or the whole body at once (side "both")
PAIR_MOVES = ("hands together", "hands apart", "feet apart", "feet together", "knees bend", "knees straight",
              "lean forward", "upright")


class PoseMove(NamedTuple):
    """One pose move asked for: its kind, side, degrees and factor.

    ``kind`` ∈ :data:`POSE_MOVES` on ``side`` ("left" / "right"; the :data:`PAIR_MOVES` take "both");
    ``degrees`` for the bends (positive = more bent, negative = opened up);
    ``factor`` scales how far the hand moves ("more" = 2, "slightly" = 0.5)."""

    kind: str
    side: str
    degrees: float = 0.0
    factor: float = 1.0


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def _outward(joints: np.ndarray, side: str) -> np.ndarray:
    """(T, 3) horizontal unit vector from the body's centre towards its ``side``: along the shoulder line."""
    lat = joints[:, 16] - joints[:, 17]                       # right → left shoulder
    lat = lat * np.array([1.0, 0.0, 1.0])
    return _unit(lat if side == "left" else -lat)


def _chain(side: str) -> tuple[int, int, int]:
    return (16, 18, 20) if side == "left" else (17, 19, 21)      # shoulder, elbow, wrist (T2M indices)


def _straight_arm(joints: np.ndarray, side: str, direction: np.ndarray) -> np.ndarray:
    s, e, w = _chain(side)
    out = joints.copy()
    upper = np.linalg.norm(joints[:, e] - joints[:, s], axis=-1, keepdims=True)
    fore = np.linalg.norm(joints[:, w] - joints[:, e], axis=-1, keepdims=True)
    out[:, e] = joints[:, s] + upper * direction
    out[:, w] = out[:, e] + fore * direction
    return out


def _tilted(vertical: np.ndarray, outward: np.ndarray, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.cos(a) * vertical + np.sin(a) * outward


def _elbow_angle(joints: np.ndarray, side: str, degrees: float | None, delta: float = 0.0,
                 chain: tuple[int, int, int] | None = None, carry: tuple[int, ...] = (),
                 backwards: bool = False) -> np.ndarray:
    """Turn the forearm (or ``chain``'s lower segment) in the limb's own plane.

    The middle joint's angle becomes ``degrees`` (None: current − ``delta``); a straight limb bends
    forwards (``backwards``: a knee's shin)."""
    s, e, w = chain or _chain(side)
    out = joints.copy()
    u = _unit(joints[:, s] - joints[:, e])                     # elbow → shoulder
    f = joints[:, w] - joints[:, e]
    fore = np.linalg.norm(f, axis=-1, keepdims=True)
    f = _unit(f)
    cos = np.clip((u * f).sum(-1), -1.0, 1.0)
    p = f - cos[:, None] * u                                   # the forearm's part across the upper arm
    # a straight arm has no plane of its own: bend it forwards (the body's facing direction)
    forward = _forward(joints) * (-1.0 if backwards else 1.0)
    forward = forward - (forward * u).sum(-1, keepdims=True) * u
    # … and a nearly straight one a plane that does not flip from frame to frame: towards the front, more so
    # the straighter it is (the bias fades out once the limb is bent 30°)
    across = np.linalg.norm(p, axis=-1, keepdims=True)
    p = _unit(p + np.maximum(0.5 - across, 0.0) * _unit(forward))
    target = np.degrees(np.arccos(cos)) - delta if degrees is None else np.full(cos.shape, degrees)
    a = np.radians(np.clip(target, MIN_ELBOW_DEG, 180.0))[:, None]
    out[:, w] = joints[:, e] + fore * (np.cos(a) * u + np.sin(a) * p)
    for c in carry:
        out[:, c] = joints[:, c] + (out[:, w] - joints[:, w])
    return out


def bend_limb(joints: np.ndarray, chain: tuple[int, int, int], degrees: np.ndarray, carry: tuple[int, ...] = (),
              backwards: bool = False) -> np.ndarray:
    """Bend the limb ``chain`` (root, middle, end T2M joints) in its own plane to ``degrees`` (T,).

    The angle is the middle joint's; the end and ``carry`` joints are moved (a knee: ``backwards``, its
    shin turns back)."""
    return _elbow_angle(np.asarray(joints, dtype=np.float64), "left", degrees, chain=chain, carry=carry,
                        backwards=backwards)


def _forward(joints: np.ndarray) -> np.ndarray:
    """(T, 3) the body's horizontal facing direction (the shoulder line's normal; left × up)."""
    return np.cross(_outward(joints, "left"), np.array([0.0, 1.0, 0.0]))


_LEGS = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}           # hip, knee, ankle, foot (T2M indices)
_UPPER = (3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)           # spine1 and everything above it
_ABOVE_SPINE1 = _UPPER[1:]
LIFT_FOOT_M = 0.25        # "lift the foot": the ankle rises this much (× factor)
FEET_STEP_M = 0.15        # "feet apart": each foot moves out this much (× factor)
LEAN_DEG = 25.0           # "lean forward": the upper body tilts this much (× factor)
MIN_KNEE_DEG = 40.0       # a crouch stops here


def _knee_deg(joints: np.ndarray, side: str) -> np.ndarray:
    h, k, a, _ = _LEGS[side]
    u, f = _unit(joints[:, h] - joints[:, k]), _unit(joints[:, a] - joints[:, k])
    return np.degrees(np.arccos(np.clip((u * f).sum(-1), -1.0, 1.0)))


def _crouch(joints: np.ndarray, target_deg) -> np.ndarray:
    """Both knees to ``target_deg(current)`` by lowering (or raising) the pelvis and all above it, feet kept."""
    drops, bones = [], {}
    for side in ("left", "right"):
        h, k, a, _ = _LEGS[side]
        l1 = np.linalg.norm(joints[:, k] - joints[:, h], axis=-1)
        l2 = np.linalg.norm(joints[:, a] - joints[:, k], axis=-1)
        bones[side] = (l1, l2)
        new = np.radians(np.clip(target_deg(_knee_deg(joints, side)), MIN_KNEE_DEG, 179.0))
        reach = np.sqrt(l1 ** 2 + l2 ** 2 - 2 * l1 * l2 * np.cos(new))
        drops.append(np.linalg.norm(joints[:, a] - joints[:, h], axis=-1) - reach)
    out = joints.copy()
    above = [0, 1, 2, *_UPPER]
    out[:, above, 1] -= np.mean(drops, axis=0)[:, None]
    for side in ("left", "right"):
        h, k, a, foot = _LEGS[side]
        out = _reach(out, side, joints[:, a], chain=(h, k, a), carry=(foot,), lengths=bones[side])
    return out


STRAIGHT_KNEE_DEG = 175.0  # "straighten the knee" opens it this far
STANCE_FROM_M = 0.02        # a foot within this of its lowest height stands on the floor (fully) …
STANCE_TO_M = 0.04          # … and one this far above it swings (in between: partly)
STANCE_PIVOT_M = 0.06       # … unless its ball is still under this and within PIVOT_M of where it stood
PIVOT_M = 0.01              # (fully; partly up to twice that)
MIN_CLEAR_KNEE_DEG = 90.0   # a knee bends back to lift a foot clear of the floor, not below this or the source's


def _stance(joints: np.ndarray, side: str, ground: float) -> np.ndarray:
    """(T,) how much the ``side`` foot stands: 1 with its heel or ball at its lowest height, 0 well above it.

    A ball that rose a little but stays where it stood (a toe-off's pivot, within :data:`PIVOT_M` of its place
    at the last frame it fully stood, under :data:`STANCE_PIVOT_M` up) still stands: counted by height alone,
    the model's walks lifted their toes two frames early (0.3–0.7 m/s where the source still stood on them)."""
    _, _, a, foot = _LEGS[side]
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


def _one_knee(joints: np.ndarray, side: str, target_deg: np.ndarray) -> np.ndarray:
    """One knee to ``target_deg`` (T,), the leg on the floor where it stood, a swinging one above it.

    Turning the shin alone, a straightened standing leg reached through the floor and its foot moved forwards
    (a walk's right foot 6.6 cm under it; the clean-up then bent the knee back, to 31 % of the way), and a bent
    one lifted its foot off the floor behind, the body floating up to 12 cm over both feet. Where the foot stands
    (by its height: :func:`_stance`) the pelvis and all above it rise, or sink, until the leg reaches its planted
    ankle at the new angle — a rise only as far as the other leg, where it stands too, reaches its own foot —
    and the leg is solved onto that ankle; where the foot swings its shin turns, bent back just enough to keep
    the foot above the floor (the lowest the source's ankle and ball go) where the longer leg would reach under
    it. In between each bone's direction is blended (blending the two ankles would bend the knee). The other leg
    keeps its ankle by IK. The bone lengths stay."""
    h, k, a, foot = _LEGS[side]
    other_side = "right" if side == "left" else "left"
    oh, ok, oa, ofoot = _LEGS[other_side]
    ground = float(joints[:, [7, 8, 10, 11], 1].min())
    l1 = np.linalg.norm(joints[:, k] - joints[:, h], axis=-1)
    l2 = np.linalg.norm(joints[:, a] - joints[:, k], axis=-1)
    stand, other = _stance(joints, side, ground), _stance(joints, other_side, ground)
    reach = np.sqrt(l1 ** 2 + l2 ** 2 - 2 * l1 * l2 * np.cos(np.radians(target_deg)))
    rise = _raise_to_reach(joints[:, h], joints[:, a], reach)
    o1 = np.linalg.norm(joints[:, ok] - joints[:, oh], axis=-1)
    o2 = np.linalg.norm(joints[:, oa] - joints[:, ok], axis=-1)
    room = _raise_to_reach(joints[:, oh], joints[:, oa], (o1 + o2) * 0.995)   # the other leg at full stretch
    full = np.where(rise > 0, np.minimum(rise, np.maximum(room, 0.0) + (1.0 - other)), rise)
    rise = stand * full
    out = joints.copy()
    out[:, [0, 1, 2, *_UPPER], 1] += rise[:, None]
    swung = bend_limb(out, (h, k, a), target_deg, carry=(foot,), backwards=True)
    # a foot leaving the floor while the body has not yet sunk all the way: its ankle that much higher, so the
    # knee is at its new angle there too
    lifted = joints[:, a] + np.maximum(rise - full, 0.0)[:, None] * np.array([0.0, 1.0, 0.0])
    planted = _reach(out, side, lifted, chain=(h, k, a), carry=(foot,), lengths=(l1, l2))
    w = stand[:, None]
    thigh = _unit(w * _unit(planted[:, k] - out[:, h]) + (1 - w) * _unit(swung[:, k] - out[:, h]))
    shin = _unit(w * _unit(planted[:, a] - planted[:, k]) + (1 - w) * _unit(swung[:, a] - swung[:, k]))
    out[:, k] = out[:, h] + l1[:, None] * thigh
    out[:, a] = out[:, k] + l2[:, None] * shin
    out[:, foot] = out[:, a] + joints[:, foot] - joints[:, a]
    out = _clear_floor(out, side, joints)
    kept = _reach(out, other_side, joints[:, oa], chain=(oh, ok, oa), carry=(ofoot,), lengths=(o1, o2))
    return np.where((np.abs(rise) > 1e-9)[:, None, None], kept, out)    # where the body stays, so does that leg


def _clear_floor(out: np.ndarray, side: str, source: np.ndarray) -> np.ndarray:
    """Bend the ``side`` knee back, each frame as little as lifts the foot clear of the floor.

    Clear: its ankle and ball no lower than the lowest they go in ``source``. A swinging straight leg is longer
    than the hip is high; swinging it out about the hip instead (circumduction) moved a foot that was leaving
    the floor 13 cm sideways for each centimetre gained, and a few degrees at the knee lift it as much."""
    h, k, a, foot = _LEGS[side]
    lows = np.array([source[:, a, 1].min(), source[:, foot, 1].min()]) - 1e-4
    now = _knee_deg(out, side)
    least = np.maximum(_knee_deg(source, side), MIN_CLEAR_KNEE_DEG)     # never bent further than the source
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


def _trunk_towards(joints: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Turn the body above spine1 about spine1 until pelvis → neck points along unit ``direction`` (T, 3).

    The pelvis, hips, legs and spine1 stay: the pelvis and its three children are one rigid group on a rig (the
    hips and spine leave it at fixed offsets), so the bend is at the lower spine, where a rig can make it. The
    neck lands on the ray from the pelvis along ``direction`` at its own distance from spine1; the upper body
    takes the shortest turn that puts it there."""
    p, s, n = joints[:, 0], joints[:, 3], joints[:, 12]                       # (T, 3) pelvis, spine1, neck
    r2 = ((n - s) ** 2).sum(-1)
    d = p - s
    b = (direction * d).sum(-1)
    length = -b + np.sqrt(np.maximum(b * b - (d * d).sum(-1) + r2, 0.0))    # |p + L·u − s| = |n − s|
    a, c = _unit(n - s), _unit(p + length[:, None] * direction - s)
    axis = np.cross(a, c)
    norm = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(norm, (a * c).sum(-1))
    axis = np.where(norm[:, None] > 1e-12, axis / np.maximum(norm, 1e-12)[:, None], np.array([1.0, 0.0, 0.0]))
    out = joints.copy()
    above = list(_ABOVE_SPINE1)
    out[:, above] = s[:, None] + qrot(axis_angle_to_quat(axis, angle)[:, None], joints[:, above] - s[:, None])
    return out


def _reach(joints: np.ndarray, side: str, target: np.ndarray, chain: tuple[int, int, int] | None = None,
           carry: tuple[int, ...] = (), lengths: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Reach the chain's end to ``target`` (T, 3) by two-bone IK (:func:`pgr2m.geometry.limb_ik.two_bone_ik`).

    The end (default the ``side`` arm's wrist) goes to ``target`` — as near as the limb reaches —, its root
    fixed, the middle joint in the plane of root, target and its current position (which keeps the limb's
    bend direction). ``carry`` joints translate with the end (a foot with its ankle). ``lengths`` (T,) × 2:
    the two bones, when ``joints`` has the root already moved."""
    s, e, w = chain or _chain(side)
    out = joints.copy()
    l1, l2 = lengths or (np.linalg.norm(joints[:, e] - joints[:, s], axis=-1),
                         np.linalg.norm(joints[:, w] - joints[:, e], axis=-1))
    # the middle joint's side: where it is now; for a limb at full stretch, a knee forwards, an elbow down (or
    # backwards when the arm itself points down)
    forward = _forward(joints)
    knee = chain is not None and e in (4, 5)
    if knee:
        # a knee bends forwards: its current side (as a fraction of the thigh) plus the facing direction, so
        # a leg near full stretch, or a target that moves past the knee's side, never flips it backwards
        hints = [(joints[:, e] - joints[:, s]) / np.maximum(l1, 1e-9)[:, None] + forward]
    else:
        hints = [joints[:, e] - joints[:, s], np.broadcast_to([0.0, -1.0, 0.0], forward.shape), -forward]
    limb = two_bone_ik(joints[:, s], target, l1, l2, hints)
    out[:, e] = limb.middle
    out[:, w] = limb.end
    for c in carry:
        out[:, c] = joints[:, c] + (out[:, w] - joints[:, w])
    return out


BODY_RADIUS_M = 0.20       # hands pulled "closer to the body" stop this far from the spine's vertical line
HAND_MOVE_M = 0.25         # how far "together" / "apart" moves each hand (× factor)


def _spine_axis(joints: np.ndarray) -> np.ndarray:
    """(T, 3) points of the body's vertical axis: the mean of pelvis and neck, horizontally."""
    return 0.5 * (joints[:, 0] + joints[:, 12])


def _hands_radial(joints: np.ndarray, side: str, scale: float) -> np.ndarray:
    """Scale the wrist's horizontal offset from the spine's axis by ``scale`` (height kept), by IK."""
    w = _chain(side)[2]
    axis = _spine_axis(joints)
    off = (joints[:, w] - axis) * np.array([1.0, 0.0, 1.0])
    r = np.linalg.norm(off, axis=-1, keepdims=True)
    # closer never moves a hand out: one already within BODY_RADIUS_M stays where it is (the floor had pushed a
    # running hand at 0.18 m out to 0.2 m, and the report called it reached)
    new_r = np.minimum(r, np.maximum(r * scale, BODY_RADIUS_M)) if scale < 1 else r * scale
    target = joints[:, w] + _unit(off) * (new_r - r)
    return _reach(joints, side, target)


def _hands_pair(joints: np.ndarray, together: bool, factor: float) -> np.ndarray:
    """Both wrists moved along the line between them, towards (``together``) or away from its midpoint."""
    lw, rw = joints[:, 20], joints[:, 21]
    gap = np.linalg.norm(lw - rw, axis=-1, keepdims=True)
    step = HAND_MOVE_M * factor
    if together:
        step = np.minimum(step, np.maximum(gap / 2 - 0.05, 0.0))  # stop with the hands 10 cm apart
    d = _unit(lw - rw) * (-step if together else step)
    out = _reach(joints, "left", lw + d)
    return _reach(out, "right", rw - d)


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


def _feet_pair(joints: np.ndarray, together: bool, factor: float) -> np.ndarray:
    """Both ankles (feet carried) moved sideways: out by ``FEET_STEP_M`` × factor, or in to 0.1 m apart.

    Sideways is the shoulder line's, which turns with the trunk at every step (±10° in a dash): taken frame by
    frame, a standing foot's new place swept along the floor with it (a dash's toes at 0.27 m/s where the take
    stands on them, against its own 0.03). Each foot's move is held from the frame its stance begins to its end."""
    lat = _outward(joints, "left")
    gap = ((joints[:, 7] - joints[:, 8]) * lat).sum(-1, keepdims=True)
    step = -np.maximum((gap - 0.1) / 2, 0.0) if together else np.full_like(gap, FEET_STEP_M * factor)
    ground = float(joints[:, [7, 8, 10, 11], 1].min())
    left = _held_while_standing(step * lat, _stance(joints, "left", ground) >= 0.5)
    right = _held_while_standing(-step * lat, _stance(joints, "right", ground) >= 0.5)
    out = _reach(joints, "left", joints[:, 7] + left, chain=(1, 4, 7), carry=(10,))
    return _reach(out, "right", joints[:, 8] + right, chain=(2, 5, 8), carry=(11,))


def move_joints(joints: np.ndarray, move: PoseMove) -> np.ndarray:
    """Apply ``move`` to every frame of ``joints`` (T, 22, 3); return a new array."""
    pair = move.kind in PAIR_MOVES
    if move.side not in (("both",) if pair else ("left", "right")):
        raise InputError(f"pose move {move.kind!r} needs side {'both' if pair else 'left or right'}; "
                         f"got {move.side!r}")
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (22, 3):
        raise InputError(f"pose moves need T2M joints (T, 22, 3); got shape {joints.shape}")
    if move.kind in ("hands together", "hands apart"):
        return _hands_pair(joints, move.kind == "hands together", move.factor)
    if move.kind in ("feet together", "feet apart"):
        return _feet_pair(joints, move.kind == "feet together", move.factor)
    if move.kind in ("knees bend", "knees straight"):
        if move.kind == "knees straight":
            return _crouch(joints, lambda deg: np.full_like(deg, 175.0))
        return _crouch(joints, lambda deg: deg - move.degrees)
    if move.kind in ("knee straight", "knee bend"):            # never bent further by a straightening
        now = _knee_deg(joints, move.side)
        target = (np.maximum(now, STRAIGHT_KNEE_DEG) if move.kind == "knee straight"
                  else np.clip(now - move.degrees, MIN_ELBOW_DEG, 180.0))
        return _one_knee(joints, move.side, target)
    if move.kind == "foot up":
        h, k, a, foot = _LEGS[move.side]
        lift = LIFT_FOOT_M * move.factor
        target = joints[:, a] + lift * np.array([0.0, 1.0, 0.0]) + 0.4 * lift * _forward(joints)
        return _reach(joints, move.side, target, chain=(h, k, a), carry=(foot,))
    if move.kind == "lean forward":                   # the trunk (pelvis → neck) tilted LEAN_DEG further forwards
        v = _unit(joints[:, 12] - joints[:, 0])
        lean = np.full(joints.shape[0], np.radians(LEAN_DEG * move.factor))
        return _trunk_towards(joints, qrot(axis_angle_to_quat(_unit(_outward(joints, "left")), lean), v))
    if move.kind == "upright":                         # pelvis → neck vertical
        return _trunk_towards(joints, np.broadcast_to(np.array([0.0, 1.0, 0.0]), (joints.shape[0], 3)))
    if move.kind == "hands in":
        return _hands_radial(joints, move.side, 1.0 - 0.5 * min(move.factor, 1.5))
    if move.kind == "hands out":
        return _hands_radial(joints, move.side, 1.0 + 0.6 * move.factor)
    up = np.array([0.0, 1.0, 0.0])
    out_dir = _outward(joints, move.side)
    if move.kind == "arm up":
        return _straight_arm(joints, move.side, _tilted(up, out_dir, RAISED_OUTWARD_DEG))
    if move.kind == "arm down":
        return _straight_arm(joints, move.side, _tilted(-up, out_dir, HANGING_OUTWARD_DEG))
    if move.kind == "elbow straight":
        return _elbow_angle(joints, move.side, 180.0)
    if move.kind == "elbow bend":
        return _elbow_angle(joints, move.side, None, move.degrees)
    raise InputError(f"pose move {move.kind!r} is unknown; expected one of {list(POSE_MOVES)}")


#: the moves and the joints each displaces, per side (27-joint indices)
_BOTH = {"both": _ARM["left"] | _ARM["right"]}
_LEG = {"left": {4, 7, 10}, "right": {5, 8, 11}}                     # knee, ankle, foot
_FEET = {"both": _LEG["left"] | _LEG["right"]}
_CROUCH = {"both": set(range(27)) - {7, 8, 10, 11}}                  # all but the planted feet
_ONE_KNEE = {"left": set(range(27)) - {8, 11}, "right": set(range(27)) - {7, 10}}   # the body rises or sinks
_TRUNK = {"both": set(_UPPER) | {22, 23, 24, 25, 26}}                # and the derived hand points and torso
POSE_MOVES: dict[str, dict[str, set[int]]] = {
    "arm up": _ARM, "arm down": _ARM, "elbow straight": _FOREARM, "elbow bend": _FOREARM, "hands in": _ARM,
    "hands out": _ARM, "hands together": _BOTH, "hands apart": _BOTH, "knee bend": _ONE_KNEE,
    "knee straight": _ONE_KNEE, "knees bend": _CROUCH, "knees straight": _CROUCH, "foot up": _LEG, "feet apart": _FEET,
    "feet together": _FEET, "lean forward": _TRUNK, "upright": _TRUNK}


def moved_categories(moves: Sequence[PoseMove]) -> list[int]:
    """Categories (ascending ids) whose joints include a joint that one of ``moves`` displaces."""
    moved: set[int] = set()
    for m in moves:
        if m.kind not in POSE_MOVES:
            raise InputError(f"pose move {m.kind!r} is unknown; expected one of {list(POSE_MOVES)}")
        moved |= POSE_MOVES[m.kind][m.side]
    return [c.index for c in CATEGORIES if moved & set(c.joints)]


def pose_move_bins(joints: np.ndarray, moves: Sequence[PoseMove], convention: str,
                   stride: int) -> tuple[np.ndarray, list[int]]:
    """Apply ``moves`` in order to ``joints`` (T, 22, 3); parse every ``stride``-th frame of the result.

    Returns the bins (⌈T / stride⌉, 70) int64 of the moved body and the categories the moves decide
    (:func:`moved_categories`); the caller copies those categories, inside its span, into the motion's codes.
    """
    moved = np.asarray(joints, dtype=np.float64)
    for m in moves:
        moved = move_joints(moved, m)
    bins = parse(moved.astype(np.float32), convention).bins[::stride]
    return np.asarray(bins, dtype=np.int64), moved_categories(moves)
