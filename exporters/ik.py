"""Rotations from positions: inverse kinematics on the motion's own skeleton, for the exporters.

Text-to-motion models give joint positions; animation tools want a rig (rest offsets + per-frame local
rotations + root translation). This module fits one:

* **Bone lengths** are constant over the clip: the median of each bone's length.
* **Rest pose** is a T-pose facing +Z with Y up (conventions of :mod:`pgr2m.geometry.rotations`) for the T2M skeleton:
  legs and spine straight, arms out sideways, feet forward. Bones that leave a joint with several children
  (the hips and spine from the pelvis, the neck and collars from spine3) keep the clip's own geometry: their
  rest offsets are the median of the offsets seen in the joint's anatomical frame, so FK reproduces the input
  exactly for rigid skeletons and to the clip's own rigidity otherwise.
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

Other skeletons work where the parent array allows: the rest pose is the first frame's directions, joints with
two or more children get a frame from their first two bones, the others swing only.

Shapes: T frames, J joints. All maths in float64 torch; results are numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.geometry.kinematics import forward_kinematics
from pgr2m.geometry.rotations import axis_angle_to_quat, matrix_to_quat, qbetween, qfix, qinv, qmul, qrot
from pgr2m.geometry.skeleton import T2M

__all__ = [
    "FrameRule",
    "IKResult",
    "solve_ik",
    "T2M_TPOSE_DIRECTIONS",
    "T2M_FRAME_RULES",
    "MIN_BONE_M",
    "rest_positions",
    "HingeRule",
    "T2M_HINGE_RULES",
    "TwistChain",
    "T2M_TWIST_CHAINS",
]

MIN_BONE_M = 1e-4  # a bone shorter than 0.1 mm (median over the clip) is a zero-length bone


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


def _hinge_twist(
    frame_q: torch.Tensor, axis: torch.Tensor, bend: torch.Tensor, limb: torch.Tensor, smooth_frames: float
) -> torch.Tensor:
    """The twist (T, 4) about ``axis`` (rest unit bone direction) to apply in the joint's frame ``frame_q``
    (T, 4) so that the world direction ``limb`` (T, 3), seen in that frame, leans towards ``bend``.

    Per frame the wanted angle φ has a confidence w: how bent the limb is (full from HINGE_FULL_WEIGHT_DEG) and
    how plausible the lean is (full within 90° of ``bend``, none beyond 135°). The applied angle is the
    confidence-weighted Gaussian average of φ over neighbouring frames (σ = ``smooth_frames``), shrunk towards
    zero where no frame nearby is bent, so it never jumps when a limb straightens or bends the other way.
    """
    d = qrot(qinv(frame_q), limb)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    perp = d - (d * axis).sum(-1, keepdim=True) * axis
    lean = perp.norm(dim=-1)
    phi = torch.atan2((torch.cross(bend.expand_as(perp), perp, dim=-1) * axis).sum(-1), (perp * bend).sum(-1))
    u = (lean / math.sin(math.radians(HINGE_FULL_WEIGHT_DEG))).clamp(0.0, 1.0)
    w = u * u * (3 - 2 * u) * ((math.radians(135.0) - phi.abs()) / math.radians(45.0)).clamp(0.0, 1.0)
    t = phi.shape[0]
    half = int(math.ceil(3 * smooth_frames))
    k = torch.exp(-0.5 * (torch.arange(-half, half + 1, dtype=phi.dtype) / smooth_frames) ** 2)
    k = (k / k.sum())[None, None]
    mode = "replicate" if t > half else "constant"

    def blur(x: torch.Tensor) -> torch.Tensor:  # (T,) → (T,) Gaussian average, edges replicated
        return torch.nn.functional.conv1d(torch.nn.functional.pad(x[None, None], (half, half), mode=mode), k)[
            0, 0
        ]

    theta = blur(w * phi) / (blur(w) + HINGE_PRIOR)
    return axis_angle_to_quat(axis.expand_as(perp), theta)


class IKResult(NamedTuple):
    """A rig fitted to positions. FK(local_rotations, root_positions, offsets) ≈ the input positions."""

    offsets: np.ndarray  # (J, 3) rest bone vectors parent→joint (root: 0), metres, rest frame = world
    local_rotations: np.ndarray  # (T, J, 4) (w, x, y, z), parent-relative; the root's is global
    root_positions: np.ndarray  # (T, 3)
    position_error_m: np.ndarray  # (J,) max over frames of |FK(IK(positions)) − positions|
    anatomical: bool  # True when the T2M anatomical frames and T-pose were used


def _frame(primary: torch.Tensor, secondary: torch.Tensor) -> torch.Tensor:
    """Orthonormal frame (..., 3, 3) with columns (e1, e2, e1×e2) from two vectors by Gram–Schmidt."""
    e1 = primary / primary.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    s = secondary - (secondary * e1).sum(-1, keepdim=True) * e1
    e2 = s / s.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.stack((e1, e2, torch.cross(e1, e2, dim=-1)), dim=-1)


def _rule_rotation(f_data: torch.Tensor, axis1: torch.Tensor, axis2: torch.Tensor) -> torch.Tensor:
    """World rotation (T, 3, 3) taking the rest frame of (axis1, axis2) onto the data frame ``f_data``."""
    f_rest = _frame(axis1, axis2)
    return f_data @ f_rest.transpose(-1, -2)


def _median_lengths(pos: torch.Tensor, parents: Sequence[int], names: Sequence[str]) -> torch.Tensor:
    par = torch.tensor([max(p, 0) for p in parents])
    lengths = (pos - pos[:, par]).norm(dim=-1).median(dim=0).values
    lengths[0] = 0.0
    for j in range(1, len(parents)):
        if lengths[j] < MIN_BONE_M:
            raise InputError(
                f"zero-length bone {names[parents[j]]}→{names[j]} "
                f"(median length {float(lengths[j]) * 1000:.3f} mm); "
                f"expected every bone to be at least {MIN_BONE_M * 1000:.1f} mm long: the two joints coincide"
            )
    return lengths


def _is_t2m(names: Sequence[str], parents: Sequence[int]) -> bool:
    return tuple(names) == T2M.joint_names and tuple(parents) == T2M.parents


def solve_ik(
    positions: np.ndarray, parents: Sequence[int], joint_names: Sequence[str], fps: float = 20.0
) -> IKResult:
    """Fit rest offsets and local rotations to world positions (T, J, 3) on the skeleton ``parents``.

    Raises :class:`InputError` for NaNs, fewer than 2 frames or zero-length bones.
    """
    pos_np = np.asarray(positions, dtype=np.float64)
    if pos_np.ndim != 3 or pos_np.shape[2] != 3 or pos_np.shape[1] != len(parents):
        raise InputError(f"IK needs positions (T, {len(parents)}, 3); got {pos_np.shape}")
    if not np.isfinite(pos_np).all():
        raise InputError("IK input positions contain NaN or inf; expected finite joint positions")
    if pos_np.shape[0] < 2:
        raise InputError(f"motion is too short: {pos_np.shape[0]} frame(s); expected at least 2 frames")
    pos = torch.from_numpy(pos_np)
    t, j, _ = pos.shape
    names = list(joint_names)
    lengths = _median_lengths(pos, parents, names)
    children: list[list[int]] = [[] for _ in range(j)]
    for c in range(1, j):
        children[parents[c]].append(c)
    anatomical = _is_t2m(names, parents)
    idx = {n: i for i, n in enumerate(names)}

    # ---- world rotations of joints with a frame rule (depend on positions only)
    rule_rot: dict[int, torch.Tensor] = {}  # joint → (T, 3, 3)
    if anatomical:
        for rule in T2M_FRAME_RULES:
            a, b = (idx[n] for n in rule.primary)
            c, d = (idx[n] for n in rule.secondary)
            f = _frame(pos[:, a] - pos[:, b], pos[:, c] - pos[:, d])
            rule_rot[idx[rule.joint]] = _rule_rotation(
                f,
                torch.tensor(rule.primary_axis, dtype=pos.dtype),
                torch.tensor(rule.secondary_axis, dtype=pos.dtype),
            )

    # ---- rest offsets
    offsets = torch.zeros(j, 3, dtype=pos.dtype)
    bone = pos - pos[:, [max(p, 0) for p in parents]]  # (T, J, 3) parent→joint vectors
    for c in range(1, j):
        p = parents[c]
        if anatomical and p in rule_rot and len(children[p]) > 1:
            # the clip's own geometry, seen in the parent's anatomical frame
            local = (rule_rot[p].transpose(-1, -2) @ bone[:, c, :, None])[..., 0]
            d = local.median(dim=0).values
        elif anatomical and names[c] in T2M_TPOSE_DIRECTIONS:
            d = torch.tensor(T2M_TPOSE_DIRECTIONS[names[c]], dtype=pos.dtype)
        else:
            d = bone[0, c]
        offsets[c] = d / d.norm().clamp_min(1e-12) * lengths[c]

    if not anatomical:  # generic skeletons: joints with ≥2 children get a frame from their first two bones
        for p in range(j):
            if len(children[p]) >= 2:
                c1, c2 = children[p][:2]
                if torch.cross(offsets[c1], offsets[c2], dim=-1).norm() > 1e-6 * lengths[c1] * lengths[c2]:
                    f = _frame(bone[:, c1], bone[:, c2])
                    rule_rot[p] = _rule_rotation(f, offsets[c1], offsets[c2])

    # ---- world rotations, parents first: rules, else the shortest swing from the parent's frame
    hinges: dict[int, tuple[int, torch.Tensor]] = {}
    shares: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}  # joint → (rest axis, twist angle (T,))
    if anatomical:
        for chain in T2M_TWIST_CHAINS:
            axis = torch.tensor(chain.axis, dtype=pos.dtype)
            rel = matrix_to_quat(rule_rot[idx[chain.start]].transpose(-1, -2) @ rule_rot[idx[chain.end]])
            rel = qfix(rel, dim=0)
            # swing–twist: the twist part about ``axis`` is (w, (v·axis) axis), its angle 2·atan2(v·axis, w)
            angle = 2.0 * torch.atan2((rel[:, 1:] * axis).sum(-1), rel[:, 0])
            for name in chain.joints:
                shares[idx[name]] = (axis, angle / (len(chain.joints) + 1))
        for h in T2M_HINGE_RULES:
            hinges[idx[h.joint]] = (idx[h.grandchild], torch.tensor(h.bend, dtype=pos.dtype))
    world: list[torch.Tensor] = [torch.zeros(t, 4, dtype=pos.dtype)] * j
    ident = torch.zeros(t, 4, dtype=pos.dtype)
    ident[:, 0] = 1.0
    for k in range(j):
        pw = world[parents[k]] if parents[k] >= 0 else ident
        if k in rule_rot:
            world[k] = matrix_to_quat(rule_rot[k])
        elif children[k]:
            c = children[k][0]
            predicted = qrot(pw, offsets[c].expand(t, 3))
            world[k] = qmul(qbetween(predicted, bone[:, c]), pw)
            if k in shares:
                axis, angle = shares[k]
                world[k] = qmul(world[k], axis_angle_to_quat(axis.expand(t, 3), angle))
            if k in hinges:
                g, bend = hinges[k]
                axis = offsets[c] / offsets[c].norm()
                world[k] = qmul(
                    world[k], _hinge_twist(world[k], axis, bend, bone[:, g], HINGE_SMOOTH_S * fps)
                )
        else:
            world[k] = pw
    world_q = torch.stack(world, dim=1)  # (T, J, 4)
    par = [max(p, 0) for p in parents]
    local = qmul(qinv(world_q[:, par]), world_q)
    local[:, 0] = world_q[:, 0]
    local = local / local.norm(dim=-1, keepdim=True)
    local = torch.where(local[:1, :, :1] < 0, -local, local)  # first frame w ≥ 0, then sign continuity
    local = qfix(local, dim=0)
    root = pos[:, 0]
    fk = forward_kinematics(local, root, offsets, parents).positions
    err = (fk - pos).norm(dim=-1).amax(dim=0)
    return IKResult(offsets.numpy(), local.numpy(), root.numpy().copy(), err.numpy(), anatomical)


def rest_positions(offsets: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """(J, 3) rest-pose joint positions (root at the origin) from rest offsets (J, 3)."""
    out = np.zeros_like(np.asarray(offsets, dtype=np.float64))
    for k in range(1, len(parents)):
        out[k] = out[parents[k]] + offsets[k]
    return out
