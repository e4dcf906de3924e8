"""Pose moves: the arm rules of editing, made on the body and read back as pose codes.

A pose code alone is a weak lever: "raise the left arm" written as *left hand above the shoulder* leaves the 20-odd
other categories that involve the left arm (elbow angle, hand distances, relative positions, segment
orientations) saying the arm hangs, and the decoder, trained on consistent codes, barely moves it (the default
model lifted the wrist 2 cm that way). A :class:`PoseMove` instead moves the arm in a copy of the source joints —
overhead, hanging, straightened, or bent by a number of degrees — parses the moved joints, and takes the codes of
**every category whose joints include a moved one** (:func:`moved_categories`), frame by frame. Everything else
keeps the source's codes. Measured on the default model ("a person walks forward", seed 0, frames 20:60): the left
wrist rises 0.45 m on average instead of 0.02 m (tests/test_default_model.py; docs/editing.md has the vocabulary).

Conventions: T2M joints (T, 22, 3), metres, Y up, the character's left at its +X when it faces +Z; moves keep
the bone lengths of each frame. Angles in degrees. Shapes: T frames, C = 70 categories.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .errors import InputError
from .posecodes import CATEGORIES, parse
from .posecodes.tables import JOINTS27

__all__ = ["PoseMove", "POSE_MOVES", "PAIR_MOVES", "move_joints", "moved_categories", "pose_move_bins"]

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


PAIR_MOVES = ("hands together", "hands apart")   # moves of both hands at once (side "both")


class PoseMove(NamedTuple):
    """``kind`` ∈ :data:`POSE_MOVES` on ``side`` ("left" / "right"; the hand-pair moves "hands together" and
    "hands apart" take "both"); ``degrees`` for "elbow bend" (positive = more bent, negative = opened up);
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


def _elbow_angle(joints: np.ndarray, side: str, degrees: float | None, delta: float = 0.0) -> np.ndarray:
    """The forearm turned in the arm's own plane to elbow angle ``degrees`` (None: current − ``delta``)."""
    s, e, w = _chain(side)
    out = joints.copy()
    u = _unit(joints[:, s] - joints[:, e])                     # elbow → shoulder
    f = joints[:, w] - joints[:, e]
    fore = np.linalg.norm(f, axis=-1, keepdims=True)
    f = _unit(f)
    cos = np.clip((u * f).sum(-1), -1.0, 1.0)
    p = f - cos[:, None] * u                                   # the forearm's part across the upper arm
    # a straight arm has no plane of its own: bend it forwards (the body's facing direction)
    forward = np.cross(_outward(joints, "left"), np.array([0.0, 1.0, 0.0]))
    forward = forward - (forward * u).sum(-1, keepdims=True) * u
    p = np.where(np.linalg.norm(p, axis=-1, keepdims=True) > 1e-4, p, forward)
    p = _unit(p)
    target = np.degrees(np.arccos(cos)) - delta if degrees is None else np.full(cos.shape, degrees)
    a = np.radians(np.clip(target, MIN_ELBOW_DEG, 180.0))[:, None]
    out[:, w] = joints[:, e] + fore * (np.cos(a) * u + np.sin(a) * p)
    return out


def _reach(joints: np.ndarray, side: str, target: np.ndarray) -> np.ndarray:
    """Two-bone IK: the wrist to ``target`` (T, 3) — as near as the arm reaches —, the shoulder fixed, the elbow
    in the plane of the shoulder, the target and the current elbow (which keeps the arm's bend direction)."""
    s, e, w = _chain(side)
    out = joints.copy()
    l1 = np.linalg.norm(joints[:, e] - joints[:, s], axis=-1)
    l2 = np.linalg.norm(joints[:, w] - joints[:, e], axis=-1)
    to = target - joints[:, s]
    d = np.clip(np.linalg.norm(to, axis=-1), np.abs(l1 - l2) + 1e-3, l1 + l2 - 1e-3)
    a = _unit(to)
    x = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)                 # along a, from the shoulder to the elbow's foot
    h = np.sqrt(np.maximum(l1 ** 2 - x ** 2, 0.0))
    pole = joints[:, e] - joints[:, s]
    pole = pole - (pole * a).sum(-1, keepdims=True) * a
    down = np.array([0.0, -1.0, 0.0])
    down = down - (a @ down)[:, None] * a                      # fallback (arm at full stretch): elbow down
    pole = np.where(np.linalg.norm(pole, axis=-1, keepdims=True) > 1e-4, pole, down)
    b = _unit(pole)
    out[:, e] = joints[:, s] + x[:, None] * a + h[:, None] * b
    out[:, w] = joints[:, s] + d[:, None] * a
    return out


BODY_RADIUS_M = 0.20       # hands pulled "closer to the body" stop this far from the spine's vertical line
HAND_MOVE_M = 0.25         # how far "together" / "apart" moves each hand (× factor)


def _spine_axis(joints: np.ndarray) -> np.ndarray:
    """(T, 3) points of the body's vertical axis: the mean of pelvis and neck, horizontally."""
    return 0.5 * (joints[:, 0] + joints[:, 12])


def _hands_radial(joints: np.ndarray, side: str, scale: float) -> np.ndarray:
    """The wrist's horizontal offset from the spine's axis scaled by ``scale`` (height kept), by IK."""
    w = _chain(side)[2]
    axis = _spine_axis(joints)
    off = (joints[:, w] - axis) * np.array([1.0, 0.0, 1.0])
    r = np.linalg.norm(off, axis=-1, keepdims=True)
    new_r = np.maximum(r * scale, BODY_RADIUS_M) if scale < 1 else r * scale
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


def move_joints(joints: np.ndarray, move: PoseMove) -> np.ndarray:
    """The joints (T, 22, 3) with ``move`` applied to every frame (a new array)."""
    pair = move.kind in PAIR_MOVES
    if move.side not in (("both",) if pair else ("left", "right")):
        raise InputError(f"pose move {move.kind!r} needs side {'both' if pair else 'left or right'}; "
                         f"got {move.side!r}")
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (22, 3):
        raise InputError(f"pose moves need T2M joints (T, 22, 3); got shape {joints.shape}")
    if pair:
        return _hands_pair(joints, move.kind == "hands together", move.factor)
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
POSE_MOVES: dict[str, dict[str, set[int]]] = {
    "arm up": _ARM, "arm down": _ARM, "elbow straight": _FOREARM, "elbow bend": _FOREARM, "hands in": _ARM,
    "hands out": _ARM, "hands together": _BOTH, "hands apart": _BOTH}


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
