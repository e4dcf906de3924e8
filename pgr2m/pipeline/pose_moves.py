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

from pgr2m.errors import InputError
from pgr2m.geometry.rotations_np import axis_angle_to_quat, qbetween, qrot, qslerp
from pgr2m.pipeline.leg_moves import STRAIGHT_KNEE_DEG, crouch, feet_pair, one_knee
from pgr2m.pipeline.limbs import (
    LEGS,
    MIN_ELBOW_DEG,
    UPPER,
    arm_chain,
    bend_in_plane,
    facing,
    knee_deg,
    outward,
    reach_to,
    unit,
)
from pgr2m.posecodes import CATEGORIES, parse
from pgr2m.posecodes.tables import JOINTS27

__all__ = ["PoseMove", "POSE_MOVES", "PAIR_MOVES", "move_joints", "moved_categories",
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


def _straight_arm(joints: np.ndarray, side: str, direction: np.ndarray) -> np.ndarray:
    s, e, w = arm_chain(side)
    out = joints.copy()
    upper = np.linalg.norm(joints[:, e] - joints[:, s], axis=-1, keepdims=True)
    fore = np.linalg.norm(joints[:, w] - joints[:, e], axis=-1, keepdims=True)
    out[:, e] = joints[:, s] + upper * direction
    out[:, w] = out[:, e] + fore * direction
    return out


def _part_way(joints: np.ndarray, side: str, full: np.ndarray, factor: float) -> np.ndarray:
    """(T, 3) the arm's direction ``factor`` of the way (by angle) from where it points to ``full`` (T, 3).

    "raise the left arm slightly" went fully overhead, as the plain instruction does (an audit): "slightly" and
    "a bit" halve a move (factor 0.5); 1 or more is the whole way."""
    if factor >= 1.0:
        return full
    s, _, w = arm_chain(side)
    now = unit(joints[:, w] - joints[:, s])
    ident = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (now.shape[0], 4))
    return unit(qrot(qslerp(ident, qbetween(now, full), np.full(now.shape[0], float(factor))), now))


def _tilted(vertical: np.ndarray, outward: np.ndarray, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.cos(a) * vertical + np.sin(a) * outward


_ABOVE_SPINE1 = UPPER[1:]
LIFT_FOOT_M = 0.25        # "lift the foot": the ankle rises this much (× factor)
LEAN_DEG = 25.0           # "lean forward": the upper body tilts this much (× factor)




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
    a, c = unit(n - s), unit(p + length[:, None] * direction - s)
    axis = np.cross(a, c)
    norm = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(norm, (a * c).sum(-1))
    axis = np.where(norm[:, None] > 1e-12, axis / np.maximum(norm, 1e-12)[:, None], np.array([1.0, 0.0, 0.0]))
    out = joints.copy()
    above = list(_ABOVE_SPINE1)
    out[:, above] = s[:, None] + qrot(axis_angle_to_quat(axis, angle)[:, None], joints[:, above] - s[:, None])
    return out


BODY_RADIUS_M = 0.20       # hands pulled "closer to the body" stop this far from the spine's vertical line
HAND_MOVE_M = 0.25         # how far "together" / "apart" moves each hand (× factor)


def _spine_axis(joints: np.ndarray) -> np.ndarray:
    """(T, 3) points of the body's vertical axis: the mean of pelvis and neck, horizontally."""
    return 0.5 * (joints[:, 0] + joints[:, 12])


def _hands_radial(joints: np.ndarray, side: str, scale: float) -> np.ndarray:
    """Scale the wrist's horizontal offset from the spine's axis by ``scale`` (height kept), by IK."""
    w = arm_chain(side)[2]
    axis = _spine_axis(joints)
    off = (joints[:, w] - axis) * np.array([1.0, 0.0, 1.0])
    r = np.linalg.norm(off, axis=-1, keepdims=True)
    # closer never moves a hand out: one already within BODY_RADIUS_M stays where it is (the floor had pushed a
    # running hand at 0.18 m out to 0.2 m, and the report called it reached)
    new_r = np.minimum(r, np.maximum(r * scale, BODY_RADIUS_M)) if scale < 1 else r * scale
    target = joints[:, w] + unit(off) * (new_r - r)
    return reach_to(joints, side, target)


def _hands_pair(joints: np.ndarray, together: bool, factor: float) -> np.ndarray:
    """Both wrists moved along the line between them, towards (``together``) or away from its midpoint."""
    lw, rw = joints[:, 20], joints[:, 21]
    gap = np.linalg.norm(lw - rw, axis=-1, keepdims=True)
    step = HAND_MOVE_M * factor
    if together:
        step = np.minimum(step, np.maximum(gap / 2 - 0.05, 0.0))  # stop with the hands 10 cm apart
    d = unit(lw - rw) * (-step if together else step)
    out = reach_to(joints, "left", lw + d)
    return reach_to(out, "right", rw - d)


def move_joints(joints: np.ndarray, move: PoseMove, fps: float = 20.0) -> np.ndarray:
    """Apply ``move`` to every frame of ``joints`` (T, 22, 3) at ``fps``; return a new array.

    The leg moves find where the feet stand over the frames given, so give them the span, not a selection."""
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
        return feet_pair(joints, move.kind == "feet together", move.factor, fps)
    if move.kind in ("knees bend", "knees straight"):
        if move.kind == "knees straight":
            return crouch(joints, lambda deg: np.full_like(deg, 175.0))
        return crouch(joints, lambda deg: deg - move.degrees)
    if move.kind in ("knee straight", "knee bend"):            # never bent further by a straightening
        now = knee_deg(joints, move.side)
        target = (np.maximum(now, STRAIGHT_KNEE_DEG) if move.kind == "knee straight"
                  else np.clip(now - move.degrees, MIN_ELBOW_DEG, 180.0))
        return one_knee(joints, move.side, target, fps)
    if move.kind == "foot up":
        h, k, a, foot = LEGS[move.side]
        lift = LIFT_FOOT_M * move.factor
        target = joints[:, a] + lift * np.array([0.0, 1.0, 0.0]) + 0.4 * lift * facing(joints)
        return reach_to(joints, move.side, target, chain=(h, k, a), carry=(foot,))
    if move.kind == "lean forward":                   # the trunk (pelvis → neck) tilted LEAN_DEG further forwards
        v = unit(joints[:, 12] - joints[:, 0])
        lean = np.full(joints.shape[0], np.radians(LEAN_DEG * move.factor))
        return _trunk_towards(joints, qrot(axis_angle_to_quat(unit(outward(joints, "left")), lean), v))
    if move.kind == "upright":                         # pelvis → neck vertical
        return _trunk_towards(joints, np.broadcast_to(np.array([0.0, 1.0, 0.0]), (joints.shape[0], 3)))
    if move.kind == "hands in":
        return _hands_radial(joints, move.side, 1.0 - 0.5 * min(move.factor, 1.5))
    if move.kind == "hands out":
        return _hands_radial(joints, move.side, 1.0 + 0.6 * move.factor)
    up = np.array([0.0, 1.0, 0.0])
    out_dir = outward(joints, move.side)
    if move.kind in ("arm up", "arm down"):
        full = (_tilted(up, out_dir, RAISED_OUTWARD_DEG) if move.kind == "arm up" else
                _tilted(-up, out_dir, HANGING_OUTWARD_DEG))
        return _straight_arm(joints, move.side, _part_way(joints, move.side, full, move.factor))
    if move.kind == "elbow straight":
        return bend_in_plane(joints, move.side, 180.0)
    if move.kind == "elbow bend":
        return bend_in_plane(joints, move.side, None, move.degrees)
    raise InputError(f"pose move {move.kind!r} is unknown; expected one of {list(POSE_MOVES)}")


#: the moves and the joints each displaces, per side (27-joint indices)
_BOTH = {"both": _ARM["left"] | _ARM["right"]}
_LEG = {"left": {4, 7, 10}, "right": {5, 8, 11}}                     # knee, ankle, foot
_FEET = {"both": _LEG["left"] | _LEG["right"]}
_CROUCH = {"both": set(range(27)) - {7, 8, 10, 11}}                  # all but the planted feet
_ONE_KNEE = {"left": set(range(27)) - {8, 11}, "right": set(range(27)) - {7, 10}}   # the body rises or sinks
_TRUNK = {"both": set(UPPER) | {22, 23, 24, 25, 26}}                # and the derived hand points and torso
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
                   stride: int, fps: float = 20.0) -> tuple[np.ndarray, list[int]]:
    """Apply ``moves`` in order to ``joints`` (T, 22, 3); parse every ``stride``-th frame of the result.

    Returns the bins (⌈T / stride⌉, 70) int64 of the moved body and the categories the moves decide
    (:func:`moved_categories`); the caller copies those categories, inside its span, into the motion's codes.
    """
    moved = np.asarray(joints, dtype=np.float64)
    for m in moves:
        moved = move_joints(moved, m, fps)
    bins = parse(moved.astype(np.float32), convention).bins[::stride]
    return np.asarray(bins, dtype=np.int64), moved_categories(moves)
