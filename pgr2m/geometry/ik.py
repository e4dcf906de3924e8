"""Rotations from positions: inverse kinematics on the motion's own skeleton.

Used by the exporters and for realising generated joints on a rig (:mod:`pgr2m.geometry.realise`).

Text-to-motion models and mocap readers give joint positions; animation tools want a rig (rest offsets +
per-frame local rotations + root translation). This module fits one, exactly wherever the positions are those
of a rig (rigid bones, rigid joint groups):

* **Bone lengths** are constant over the clip: the median of each bone's length, so a source skeleton keeps its
  own proportions.
* **Translating root children.** A bone from the root whose length changes over the clip (mocap whose root
  stays at the origin or on the floor while ``Hips`` travels) is not a bone: that child gets an animated
  translation in the root's frame (as the source file's position channels), exact at every frame.
* **Rest pose** is a T-pose facing +Z with Y up (conventions of :mod:`pgr2m.geometry.rotations`) for the T2M
  skeleton: legs and spine straight, arms out sideways, feet forward. Bones that leave a joint with several
  children (the hips and spine from the pelvis, the neck and collars from spine3) keep the clip's own geometry:
  their rest offsets are the median of the offsets seen in the joint's anatomical frame, so FK reproduces the
  input exactly for rigid skeletons and to the clip's own rigidity otherwise.
* **Anatomical frames** give full rotations (swing and twist) where the bones allow: the pelvis from the hip
  line and the spine, the chest (spine3) from the shoulder (collar) line and the neck, each ankle from the
  foot–toe direction and the shin. Every other joint takes the shortest swing from its parent's frame onto its
  bone direction (no twist of its own), so the whole rig is defined relative to the body, not the world: a
  character facing backwards or lying down gets the same local rotations.
* **Torso twist** between the pelvis and chest frames is shared equally by spine1, spine2 and spine3
  (:class:`TwistChain`).
* **Hinges**: thighs and upper arms are then twisted about their bone to the bend plane of the limb
  (:class:`HingeRule`), so knees flex about their local X and elbows about their local Y.
* **Continuity**: quaternion signs are made continuous along time (no flips).

Other skeletons (mocap BVH, KIT-ML): the rest pose is the first (rest) frame's bone directions, a joint with two or
more children takes the rotation that best maps all its rigid child bones (least squares, exact when they are
rigid), the others swing only.

Shapes: T frames, J joints. NumPy float64 (no torch: exporting must not need it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.kinematics_np import forward_kinematics_np, rest_positions
from pgr2m.geometry.rotations_np import (
    axis_angle_to_quat,
    cross,
    matrix_to_quat,
    qbetween,
    qfix,
    qinv,
    qmul,
    qrot,
)

__all__ = [
    "FrameRule",
    "IKResult",
    "solve_ik",
    "forward_kinematics_np",
    "T2M_TPOSE_DIRECTIONS",
    "T2M_FRAME_RULES",
    "MIN_BONE_M",
    "RIGID_TOLERANCE_M",
    "translating_children",
    "rest_positions",
    "HingeRule",
    "T2M_HINGE_RULES",
    "TwistChain",
    "T2M_TWIST_CHAINS",
]

MIN_BONE_M = 1e-4  # a bone shorter than 0.1 mm (median over the clip) is a zero-length bone
RIGID_TOLERANCE_M = 1e-4  # a root child whose distance to the root varies more than this translates

# The T2M skeleton's names and parents (as pgr2m.geometry.skeleton.T2M, which this module must not import:
# it loads torch).
_T2M_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip
_T2M_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)


@dataclass(frozen=True)
class FrameRule:
    """A joint whose world rotation comes from two body vectors (each a difference of two joints' positions).

    ``primary = p[a] - p[b]`` maps exactly onto the rest axis ``primary_axis``; ``secondary`` (orthogonalised
    against it) onto ``secondary_axis``. Rest axes are orthogonal unit vectors in the rest (T-pose) frame.
    """

    joint: str
    primary: tuple[str, str]
    primary_axis: tuple[float, float, float]
    secondary: tuple[str, str]
    secondary_axis: tuple[float, float, float]


# The anatomical frames of the T2M skeleton (joint names as in pgr2m.geometry.skeleton.T2M).
T2M_FRAME_RULES: tuple[FrameRule, ...] = (
    FrameRule(
        "pelvis", ("left_hip", "right_hip"), (1, 0, 0), ("spine1", "pelvis"), (0, 1, 0)
    ),  # hip line, spine
    FrameRule(
        "spine3", ("left_collar", "right_collar"), (1, 0, 0), ("neck", "spine3"), (0, 1, 0)
    ),  # shoulder line
    FrameRule(
        "left_ankle", ("left_foot", "left_ankle"), (0, 0, 1), ("left_knee", "left_ankle"), (0, 1, 0)
    ),  # foot–toe
    FrameRule(
        "right_ankle", ("right_foot", "right_ankle"), (0, 0, 1), ("right_knee", "right_ankle"), (0, 1, 0)
    ),
)

# T-pose rest directions (unit, world = parent frame at rest) of the bone parent→joint, for bones that do
# not leave a joint with several children (those take the clip's median geometry instead).
T2M_TPOSE_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "left_knee": (0, -1, 0), "right_knee": (0, -1, 0),
    "left_ankle": (0, -1, 0), "right_ankle": (0, -1, 0),
    "left_foot": (0, 0, 1), "right_foot": (0, 0, 1),
    "spine2": (0, 1, 0), "spine3": (0, 1, 0), "head": (0, 1, 0),
    "left_shoulder": (1, 0, 0), "left_elbow": (1, 0, 0), "left_wrist": (1, 0, 0),
    "right_shoulder": (-1, 0, 0), "right_elbow": (-1, 0, 0), "right_wrist": (-1, 0, 0),
}  # fmt: skip


@dataclass(frozen=True)
class HingeRule:
    """A limb root (thigh, upper arm) twisted about its bone so that the next joint bends about one local axis.

    When the limb is bent, the grandchild bone (shin, forearm) seen in ``joint``'s frame leans away from the
    bone axis; the twist turns ``joint`` so that this lean points along ``bend`` (a rest-frame unit vector
    perpendicular to the bone): the knee then flexes about its local X, the elbow about its local Y. A nearly
    straight limb (bend under ``full_weight_deg``) or a lean more than 120° off ``bend`` fades to no twist, so
    the rotation stays continuous. Positions are unaffected (the twist is about the bone).
    """

    joint: str
    child: str
    grandchild: str
    bend: tuple[float, float, float]


@dataclass(frozen=True)
class TwistChain:
    """Joints between two anatomical frames that share the twist between them about the rest ``axis``.

    Without it the chest frame would carry the whole torso twist (hips one way, shoulders the other) in one
    joint; each of ``joints`` (single-child joints along ``axis``) takes an equal share, the end frame the rest.
    """

    start: str
    joints: tuple[str, ...]
    end: str
    axis: tuple[float, float, float]


T2M_TWIST_CHAINS: tuple[TwistChain, ...] = (TwistChain("pelvis", ("spine1", "spine2"), "spine3", (0, 1, 0)),)

HINGE_FULL_WEIGHT_DEG = 20.0
HINGE_PRIOR = 0.02  # weight of "no twist" in the hinge average (a fully bent frame weighs ~1)
HINGE_SMOOTH_S = 0.1  # σ of the hinge average, seconds

# Knees flex backwards (the shin leans towards −Z in the T-pose frame), elbows forwards (+Z).
T2M_HINGE_RULES: tuple[HingeRule, ...] = (
    HingeRule("left_hip", "left_knee", "left_ankle", (0, 0, -1)),
    HingeRule("right_hip", "right_knee", "right_ankle", (0, 0, -1)),
    HingeRule("left_shoulder", "left_elbow", "left_wrist", (0, 0, 1)),
    HingeRule("right_shoulder", "right_elbow", "right_wrist", (0, 0, 1)),
)


def _blur(x: np.ndarray, sigma: float) -> np.ndarray:
    """(T,) → (T,) Gaussian average with σ = ``sigma`` frames, edges replicated (zero past short clips)."""
    half = int(math.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k = k / k.sum()
    mode = "edge" if x.shape[0] > half else "constant"
    return np.convolve(np.pad(x, (half, half), mode=mode), k, mode="valid")


def _hinge_twist(
    frame_q: np.ndarray, axis: np.ndarray, bend: np.ndarray, limb: np.ndarray, smooth_frames: float
) -> np.ndarray:
    """Return the twist (T, 4) about ``axis`` that makes a limb lean towards ``bend``.

    ``axis`` is the rest unit bone direction; the twist applies in the joint's frame ``frame_q`` (T, 4) so that
    the world direction ``limb`` (T, 3), seen in that frame, leans towards ``bend``.

    Per frame the wanted angle φ has a confidence w: how bent the limb is (full from HINGE_FULL_WEIGHT_DEG) and
    how plausible the lean is (full within 90° of ``bend``, none beyond 135°). The applied angle is the
    confidence-weighted Gaussian average of φ over neighbouring frames (σ = ``smooth_frames``), shrunk towards
    zero where no frame nearby is bent, so it never jumps when a limb straightens or bends the other way.
    """
    d = qrot(qinv(frame_q), limb)
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    perp = d - (d * axis).sum(-1, keepdims=True) * axis
    lean = np.linalg.norm(perp, axis=-1)
    phi = np.arctan2((cross(np.broadcast_to(bend, perp.shape), perp) * axis).sum(-1), (perp * bend).sum(-1))
    u = np.clip(lean / math.sin(math.radians(HINGE_FULL_WEIGHT_DEG)), 0.0, 1.0)
    w = u * u * (3 - 2 * u) * np.clip((math.radians(135.0) - np.abs(phi)) / math.radians(45.0), 0.0, 1.0)
    theta = _blur(w * phi, smooth_frames) / (_blur(w, smooth_frames) + HINGE_PRIOR)
    return axis_angle_to_quat(np.broadcast_to(axis, perp.shape), theta)


class IKResult(NamedTuple):
    """A rig fitted to positions. FK(local_rotations, translations) ≈ the input positions."""

    offsets: np.ndarray  # (J, 3) rest bone vectors parent→joint (root: 0), metres, rest frame = world
    local_rotations: np.ndarray  # (T, J, 4) (w, x, y, z), parent-relative; the root's is global
    root_positions: np.ndarray  # (T, 3)
    position_error_m: np.ndarray  # (J,) max over frames of |FK(IK(positions)) − positions|
    anatomical: bool  # True when the T2M anatomical frames and T-pose were used
    translations: np.ndarray  # (T, J, 3) local translations: offsets, root positions, translating children
    animated: tuple[int, ...]  # joints whose translation is animated: the root, then translating root children
    bone_error_m: np.ndarray  # (J,) max over frames of the error of the bone parent→joint itself: where the
    # rig fails to follow (a non-rigid bone or joint group), as opposed to errors inherited from above


def _frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Orthonormal frame (..., 3, 3) with columns (e1, e2, e1×e2) from two vectors by Gram–Schmidt."""
    e1 = primary / np.maximum(np.linalg.norm(primary, axis=-1, keepdims=True), 1e-12)
    s = secondary - (secondary * e1).sum(-1, keepdims=True) * e1
    e2 = s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-12)
    return np.stack((e1, e2, cross(e1, e2)), axis=-1)


def _rule_rotation(f_data: np.ndarray, axis1: np.ndarray, axis2: np.ndarray) -> np.ndarray:
    """World rotation (T, 3, 3) taking the rest frame of (axis1, axis2) onto the data frame ``f_data``."""
    return f_data @ _frame(axis1, axis2).T


def _best_rotation(rest: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Fit rotations (T, 3, 3) R minimising Σ_c |R rest_c − data_t,c|² (Kabsch): rest (N, 3), data (T, N, 3)."""
    h = np.einsum("ci,tcj->tij", rest, data)  # (T, 3, 3) Σ rest_c data_c^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    fix = np.ones((h.shape[0], 3))
    fix[:, 2] = np.where(d == 0, 1.0, d)
    return np.swapaxes(vt, -1, -2) @ (fix[:, :, None] * np.swapaxes(u, -1, -2))


def _check_lengths(lengths: np.ndarray, parents: Sequence[int], names: Sequence[str],
                   translating: set[int]) -> None:
    for j in range(1, len(parents)):
        if j not in translating and lengths[j] < MIN_BONE_M:
            raise InputError(
                f"zero-length bone {names[parents[j]]}→{names[j]} "
                f"(median length {float(lengths[j]) * 1000:.3f} mm); "
                f"expected every bone to be at least {MIN_BONE_M * 1000:.1f} mm long: the two joints coincide"
            )


def _is_t2m(names: Sequence[str], parents: Sequence[int]) -> bool:
    return tuple(names) == _T2M_NAMES and tuple(parents) == _T2M_PARENTS


def translating_children(positions: np.ndarray, parents: Sequence[int]) -> tuple[int, ...]:
    """Children of the root (joint 0) whose distance to it varies by more than :data:`RIGID_TOLERANCE_M`.

    They are not bones but the body's own travel under a ground root (mocap whose root stays on the floor
    while ``Hips`` moves): their translations are animated, never held at a length."""
    pos = np.asarray(positions, dtype=np.float64)
    kids = [c for c, p in enumerate(parents) if p == 0]
    if not kids:
        return ()
    d = np.linalg.norm(pos[:, kids] - pos[:, :1], axis=-1)                 # (T, children of the root)
    stretch = d.max(axis=0) - d.min(axis=0)
    return tuple(c for c, s in zip(kids, stretch, strict=True) if s > RIGID_TOLERANCE_M)


def solve_ik(
    positions: np.ndarray, parents: Sequence[int], joint_names: Sequence[str], fps: float = 20.0,
    rest_frames: np.ndarray | None = None,
) -> IKResult:
    """Fit rest offsets and local rotations to world positions (T, J, 3) on the skeleton ``parents``.

    ``rest_frames`` (T,) bool: the frames the rig itself (bone lengths, rest offsets) is measured on — frames
    of a rig left as they are beside changed ones, so that the rig stays theirs and FK reproduces them
    exactly; None: every frame. Raises :class:`InputError` for NaNs, fewer than 2 frames or zero-length bones.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != len(parents):
        raise InputError(f"IK needs positions (T, {len(parents)}, 3); got {pos.shape}")
    if not np.isfinite(pos).all():
        raise InputError("IK input positions contain NaN or inf; expected finite joint positions")
    if pos.shape[0] < 2:
        raise InputError(f"motion is too short: {pos.shape[0]} frame(s); expected at least 2 frames")
    t, j, _ = pos.shape
    parents = tuple(int(p) for p in parents)
    names = list(joint_names)
    par = [max(p, 0) for p in parents]
    bone = pos - pos[:, par]  # (T, J, 3) parent→joint vectors
    bone[:, 0] = 0.0
    per_frame = np.linalg.norm(bone, axis=-1)  # (T, J)
    rf = np.arange(t) if rest_frames is None else np.flatnonzero(np.asarray(rest_frames, dtype=bool))
    if rest_frames is not None and (np.shape(rest_frames) != (t,) or rf.size == 0):
        raise InputError(f"IK rest_frames must be (T,) = ({t},) bool with a frame set; got shape "
                         f"{np.shape(rest_frames)}, {rf.size} set")
    lengths = np.median(per_frame[rf], axis=0)
    lengths[0] = 0.0
    children = child_lists(parents)
    translating = set(translating_children(pos, parents))
    _check_lengths(lengths, parents, names, translating)
    rigid_children = [[c for c in children[k] if c not in translating] for k in range(j)]
    anatomical = _is_t2m(names, parents)
    idx = {n: i for i, n in enumerate(names)}

    # ---- world rotations of joints with a frame rule (depend on positions only)
    rule_rot: dict[int, np.ndarray] = {}  # joint → (T, 3, 3)
    if anatomical:
        for rule in T2M_FRAME_RULES:
            a, b = (idx[n] for n in rule.primary)
            c, d = (idx[n] for n in rule.secondary)
            f = _frame(pos[:, a] - pos[:, b], pos[:, c] - pos[:, d])
            rule_rot[idx[rule.joint]] = _rule_rotation(
                f, np.array(rule.primary_axis, dtype=np.float64), np.array(rule.secondary_axis, dtype=np.float64)
            )

    # ---- rest offsets
    offsets = np.zeros((j, 3))
    for c in range(1, j):
        p = parents[c]
        if anatomical and p in rule_rot and len(children[p]) > 1:
            # the clip's own geometry, seen in the parent's anatomical frame
            d = np.median(np.einsum("tji,tj->ti", rule_rot[p][rf], bone[rf, c]), axis=0)
        elif anatomical and names[c] in T2M_TPOSE_DIRECTIONS:
            d = np.array(T2M_TPOSE_DIRECTIONS[names[c]], dtype=np.float64)
        else:
            d = bone[rf[0], c]
        if c in translating:  # its rest translation: straight up from the root at its median height
            offsets[c] = [0.0, float(np.median(bone[rf, c, 1])), 0.0]
        else:
            offsets[c] = d / max(float(np.linalg.norm(d)), 1e-12) * lengths[c]

    if not anatomical:  # generic skeletons: joints with ≥2 rigid children fit them all (least squares)
        for p in range(j):
            kids = rigid_children[p]
            if len(kids) >= 2:
                rest = offsets[kids]
                spread = np.linalg.svd(rest, compute_uv=False)
                if spread[1] > 1e-6 * max(spread[0], 1e-12):  # not all along one line
                    rule_rot[p] = _best_rotation(rest, bone[:, kids])
        if translating and 0 not in rule_rot and not rigid_children[0]:
            rule_rot[0] = np.broadcast_to(np.eye(3), (t, 3, 3))  # a root carrying only translations: identity

    # ---- world rotations, parents first: rules, else the shortest swing from the parent's frame
    hinges: dict[int, tuple[int, np.ndarray]] = {}
    shares: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # joint → (rest axis, twist angle (T,))
    if anatomical:
        for chain in T2M_TWIST_CHAINS:
            axis = np.array(chain.axis, dtype=np.float64)
            rel = matrix_to_quat(np.swapaxes(rule_rot[idx[chain.start]], -1, -2) @ rule_rot[idx[chain.end]])
            rel = qfix(rel, axis=0)
            # swing–twist: the twist part about ``axis`` is (w, (v·axis) axis), its angle 2·atan2(v·axis, w)
            angle = 2.0 * np.arctan2((rel[:, 1:] * axis).sum(-1), rel[:, 0])
            for name in chain.joints:
                shares[idx[name]] = (axis, angle / (len(chain.joints) + 1))
        for h in T2M_HINGE_RULES:
            hinges[idx[h.joint]] = (idx[h.grandchild], np.array(h.bend, dtype=np.float64))
    world = np.zeros((t, j, 4))
    ident = np.zeros((t, 4))
    ident[:, 0] = 1.0
    for k in range(j):
        pw = world[:, parents[k]] if parents[k] >= 0 else ident
        if k in rule_rot:
            world[:, k] = matrix_to_quat(rule_rot[k])
        elif rigid_children[k]:
            c = rigid_children[k][0]
            predicted = qrot(pw, np.broadcast_to(offsets[c], (t, 3)))
            world[:, k] = qmul(qbetween(predicted, bone[:, c]), pw)
            if k in shares:
                axis, angle = shares[k]
                world[:, k] = qmul(world[:, k], axis_angle_to_quat(np.broadcast_to(axis, (t, 3)), angle))
            if k in hinges:
                g, bend = hinges[k]
                axis = offsets[c] / np.linalg.norm(offsets[c])
                world[:, k] = qmul(
                    world[:, k], _hinge_twist(world[:, k], axis, bend, bone[:, g], HINGE_SMOOTH_S * fps)
                )
        else:
            world[:, k] = pw
    local = qmul(qinv(world[:, par]), world)
    local[:, 0] = world[:, 0]
    local = local / np.linalg.norm(local, axis=-1, keepdims=True)
    local = qfix(local, axis=0, start_positive=True)  # first frame w ≥ 0, then sign continuity
    trans = np.broadcast_to(offsets, (t, j, 3)).copy()
    trans[:, 0] = pos[:, 0]
    for c in sorted(translating):
        trans[:, c] = qrot(qinv(local[:, 0]), bone[:, c])  # in the root's frame
    fk, _ = forward_kinematics_np(local, trans, parents)
    err = np.linalg.norm(fk - pos, axis=-1).max(axis=0)
    bone_err = np.linalg.norm((fk - fk[:, par]) - bone, axis=-1).max(axis=0)
    bone_err[0] = err[0]
    animated = (0, *sorted(translating))
    return IKResult(offsets, local, pos[:, 0].copy(), err, anatomical, trans, animated, bone_err)
