"""The HumanML3D motion representation: joints (T, J, 3) ↔ features (T−1, 12J−1).

The forward direction is HumanML3D's whole feature process (official code), reproduced with
its quirks so that features match the released data:

1. uniform skeleton — IK on the clip, FK with the canonical bone lengths, root trajectory scaled by the leg ratio;
2. floor — the clip's lowest joint at y = 0;  3. root x, z of frame 0 at the origin;
4. face +Z — frame 0's hip + shoulder "across" vector defines forward;
5. foot contacts — squared displacement between frames below the skeleton's threshold;
6. rotations — IK with a Gaussian-smoothed heading (σ = 20 frames), r[0] forced to identity, chain accumulation
   restarting from the root rotation at every chain, and the hip-vector sign swap inside the IK heading;
7.–10. root angular/linear velocity, rotation-invariant (RIC) positions, local joint velocities, 6D rotations.

The result has T−1 rows. The inverse, :func:`features_to_joints` ("recover from ric"), integrates the root and
un-rotates the RIC positions; it does not use the 6D rotations. Feature layout for J joints (F = 12J − 1):

====================  =======================  ===============================================
slice                 dims (J = 22)            content
====================  =======================  ===============================================
0                     1                        root yaw velocity (half the per-frame yaw change, rad)
1:3                   2                        root linear velocity (x, z) in the heading frame of t+1
3                     1                        root height y (m)
4 : 4+3(J−1)          63                       RIC positions of joints 1..J−1
… : +6(J−1)           126                      6D local rotations of joints 1..J−1
… : +3J               66                       local velocities of joints 0..J−1
last 4                4                        foot contacts (skeleton.contact_order)
====================  =======================  ===============================================
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.geometry.rotations import qbetween, qfix, qinv, qmul, qrot, quat_to_cont6d
from pgr2m.geometry.skeleton import T2M, Skeleton, skeleton_for_joints
from pgr2m.geometry.time_filters import gaussian_nearest

__all__ = [
    "FeatureSlices",
    "feature_slices",
    "joints_to_features",
    "features_to_joints",
    "features_to_joints_torch",
    "hml_inverse_kinematics",
    "hml_forward_kinematics",
    "uniform_skeleton",
    "canonicalize_joints",
    "rigid_bones",
]

_UP = (0.0, 1.0, 0.0)
_FWD = (0.0, 0.0, 1.0)


class FeatureSlices(NamedTuple):
    """Where each part of the F feature dims lies, for J joints."""

    root_yaw_velocity: slice
    root_linear_velocity: slice
    root_height: slice
    ric: slice
    rotations_6d: slice
    local_velocity: slice
    contacts: slice


def feature_slices(num_joints: int = 22) -> FeatureSlices:
    """Return the slices of the F = 12J − 1 feature dims for ``num_joints`` joints."""
    j = num_joints
    a = 4 + 3 * (j - 1)
    b = a + 6 * (j - 1)
    c = b + 3 * j
    return FeatureSlices(slice(0, 1), slice(1, 3), slice(3, 4), slice(4, a), slice(a, b), slice(b, c),
                         slice(c, c + 4))


# ---------------------------------------------------------------------------------------------- HumanML3D IK/FK
def _heading_quat(joints: torch.Tensor, skel: Skeleton, smooth_sigma: float | None, ik_quirk: bool) -> torch.Tensor:
    """Per-frame root rotation (T, 4) taking the body's forward to +Z; joints (T, J, 3) float64."""
    r_hip, l_hip, r_sh, l_sh = skel.face_joints
    if ik_quirk:  # HumanML3D's IK unpacks the first two face indices swapped: hips become left − right
        r_hip, l_hip = l_hip, r_hip
    across = (joints[:, r_hip] - joints[:, l_hip]) + (joints[:, r_sh] - joints[:, l_sh])
    across = across / across.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    up = joints.new_tensor(_UP).expand_as(across)
    forward = torch.cross(up, across, dim=-1)
    if smooth_sigma:
        forward = torch.from_numpy(gaussian_nearest(forward.numpy(), smooth_sigma))
    forward = forward / forward.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return qbetween(forward, joints.new_tensor(_FWD).expand_as(forward))


def hml_inverse_kinematics(joints: torch.Tensor, skel: Skeleton = T2M, smooth_sigma: float | None = None
                           ) -> torch.Tensor:
    """HumanML3D's IK: joints (T, J, 3) → quaternions (T, J, 4) in its chain convention.

    The quaternion of joint j rotates the template direction of bone parent→j onto the observed direction, relative
    to the rotation accumulated along j's chain, which starts from the root rotation at every chain (so the collars
    are relative to the root heading). r[0] is identity.
    """
    t = joints.shape[0]
    quats = torch.zeros(t, skel.num_joints, 4, dtype=joints.dtype)
    quats[..., 0] = 1.0
    root = _heading_quat(joints, skel, smooth_sigma, ik_quirk=True)
    root[0] = root.new_tensor([1.0, 0.0, 0.0, 0.0])
    quats[:, 0] = root
    raw = torch.tensor(skel.raw_offsets, dtype=joints.dtype)
    for chain in skel.chains:
        acc = root
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            u = raw[b].expand(t, 3)
            v = joints[:, b] - joints[:, a]
            local = qmul(qinv(acc), qbetween(u, v))
            quats[:, b] = local
            acc = qmul(acc, local)
    return quats


def hml_forward_kinematics(quats: torch.Tensor, root_pos: torch.Tensor, offsets: torch.Tensor,
                           skel: Skeleton = T2M) -> torch.Tensor:
    """Run the FK matching :func:`hml_inverse_kinematics`: quats (T, J, 4), root (T, 3), offsets (J, 3) → (T, J, 3).

    Not the parent-tree FK of :mod:`pgr2m.geometry.kinematics`: HumanML3D's features walk the skeleton's
    kinematic chains, each chain restarting from the root's rotation, and a joint's rotation turns its own bone
    (not its children's). The feature extraction (§IV-A's motion representation) is defined by this convention."""
    t = quats.shape[0]
    out = torch.zeros(t, skel.num_joints, 3, dtype=quats.dtype)
    out[:, 0] = root_pos
    for chain in skel.chains:
        acc = quats[:, 0]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            acc = qmul(acc, quats[:, b])
            out[:, b] = qrot(acc, offsets[b].expand(t, 3)) + out[:, a]
    return out


def _refit(joints: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, skel: Skeleton) -> torch.Tensor:
    """Give joints (T, J, 3) the bone lengths of ``offsets`` (J, 3), keeping every bone's direction.

    IK on the joints, then FK from ``root`` (T, 3) with the offsets.
    """
    return hml_forward_kinematics(hml_inverse_kinematics(joints, skel, smooth_sigma=None), root, offsets, skel)


def uniform_skeleton(joints: torch.Tensor, skel: Skeleton = T2M, target_offsets: torch.Tensor | None = None
                     ) -> torch.Tensor:
    """Retarget (T, J, 3) to the canonical bone lengths (step 1), scaling the root path by the leg-length ratio."""
    tgt = skel.canonical_offsets(joints.dtype) if target_offsets is None else target_offsets.to(joints.dtype)
    parents = skel.parents
    src_len = torch.stack([(joints[0, b] - joints[0, parents[b]]).norm() for b in skel.lower_leg]).sum()
    tgt_len = sum(tgt[b].abs().max() for b in skel.lower_leg)
    if float(src_len) < 1e-8:
        raise InputError("cannot retarget: the source skeleton's leg has zero length in frame 0")
    return _refit(joints, joints[:, 0] * (tgt_len / src_len), tgt, skel)


def rigid_bones(joints: np.ndarray | torch.Tensor, skeleton: Skeleton | None = None) -> np.ndarray:
    """Give (T, J, 3) joints the skeleton's canonical bone lengths, keeping the root path and every bone's direction.

    Joints recovered from generated features (:func:`features_to_joints`) come from RIC positions that the network
    predicts independently per joint, so their bones stretch from frame to frame. A rig cannot stretch: exporters
    fit rotations to fixed bones. Projecting here (IK, then FK with the canonical offsets, root untouched) makes the
    Motion record, its exports and its renders agree. Float64 inside; returns float32 (T, J, 3).
    """
    pos, skel = _as_joints(joints, skeleton)                              # float64, checked
    return _refit(pos, pos[:, 0], skel.canonical_offsets(torch.float64), skel).float().numpy()


def canonicalize_joints(joints: torch.Tensor, skel: Skeleton = T2M) -> torch.Tensor:
    """Put joints (T, J, 3) on the floor at y = 0, frame-0 root x, z at the origin, frame 0 facing +Z (steps 2–4)."""
    joints = joints.clone()
    joints[..., 1] -= joints[..., 1].min()
    joints = joints - joints[0, 0] * joints.new_tensor([1.0, 0.0, 1.0])
    q = _heading_quat(joints[:1], skel, None, ik_quirk=False)  # (1, 4), the true hip + shoulder heading
    return qrot(q[:, None].expand(joints.shape[:2] + (4,)), joints)


# ---------------------------------------------------------------------------------------------- joints → features
def _as_joints(joints: np.ndarray | torch.Tensor, skel: Skeleton | None) -> tuple[torch.Tensor, Skeleton]:
    arr = torch.as_tensor(np.asarray(joints) if not isinstance(joints, torch.Tensor) else joints)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise InputError(f"joints must have shape (T, J, 3); got {tuple(arr.shape)}")
    skel = skel or skeleton_for_joints(arr.shape[1])
    if arr.shape[1] != skel.num_joints:
        raise InputError(f"joints have {arr.shape[1]} joints; the {skel.name} skeleton has {skel.num_joints}")
    if arr.shape[0] < 2:
        raise InputError(f"a motion needs at least 2 frames for features; got {arr.shape[0]}")
    arr = arr.detach().to(torch.float64)
    if not torch.isfinite(arr).all():
        raise InputError("joints contain NaN or inf values")
    return arr, skel


def joints_to_features(joints: np.ndarray | torch.Tensor, skeleton: Skeleton | None = None,
                       target_offsets: torch.Tensor | None = None, retarget: bool = True) -> np.ndarray:
    """HumanML3D features (T−1, 12J−1) float32 from global joints (T, J, 3) in metres, Y up.

    ``retarget=False`` skips the uniform-skeleton step (for skeletons without canonical lengths, e.g. KIT-ML unless
    ``target_offsets`` are given).
    """
    pos, skel = _as_joints(joints, skeleton)
    if retarget and (target_offsets is not None or skel is T2M):
        pos = uniform_skeleton(pos, skel, target_offsets)
    pos = canonicalize_joints(pos, skel)
    glob = pos  # G: global positions facing +Z at frame 0

    # 5. foot contacts (T−1 each), feature order skel.contact_order
    disp = ((glob[1:] - glob[:-1]) ** 2).sum(-1)  # (T−1, J)
    contacts = (disp[:, list(skel.contact_order)] < skel.feet_threshold).to(torch.float64)

    # 6. rotations with the smoothed heading
    quats = qfix(hml_inverse_kinematics(glob, skel, smooth_sigma=20.0), dim=0)
    r_rot = quats[:, 0]  # (T, 4)
    cont6d = quat_to_cont6d(quats)  # (T, J, 6)

    # 7. root quantities
    lin_vel = qrot(r_rot[1:], glob[1:, 0] - glob[:-1, 0])  # (T−1, 3)
    ang_vel = qmul(r_rot[1:], qinv(r_rot[:-1]))  # (T−1, 4)

    # 8. RIC: remove each frame's root x, z, rotate by r[t]
    ric = glob - glob[:, :1] * glob.new_tensor([1.0, 0.0, 1.0])
    ric = qrot(r_rot[:, None].expand(ric.shape[:2] + (4,)), ric)

    # 9. local velocities rotated by r[t]
    local_vel = qrot(r_rot[:-1, None].expand(glob.shape[0] - 1, glob.shape[1], 4), glob[1:] - glob[:-1])

    n = glob.shape[0] - 1
    feats = torch.cat(
        (
            torch.asin(ang_vel[:, 2:3].clamp(-1.0, 1.0)),
            lin_vel[:, [0, 2]],
            ric[:-1, 0, 1:2],
            ric[:-1, 1:].reshape(n, -1),
            cont6d[:-1, 1:].reshape(n, -1),
            local_vel.reshape(n, -1),
            contacts,
        ),
        dim=-1,
    )
    return feats.to(torch.float32).numpy()


# ---------------------------------------------------------------------------------------------- features → joints
def features_to_joints_torch(features: torch.Tensor, num_joints: int = 22) -> torch.Tensor:
    """Recover-from-ric, batched and differentiable: features (..., T, F) → joints (..., T, J, 3)."""
    f = features
    expected = 12 * num_joints - 1
    if f.shape[-1] != expected:
        raise InputError(f"features have width {f.shape[-1]}; expected {expected} for {num_joints} joints")
    yaw_half = torch.cumsum(f[..., :-1, 0], dim=-1)
    yaw_half = torch.cat((torch.zeros_like(f[..., :1, 0]), yaw_half), dim=-1)  # a_t, (..., T)
    zero = torch.zeros_like(yaw_half)
    q = torch.stack((torch.cos(yaw_half), zero, torch.sin(yaw_half), zero), dim=-1)  # (..., T, 4)
    q_inv = qinv(q)
    vel = torch.zeros(f.shape[:-1] + (3,), dtype=f.dtype, device=f.device)
    vel[..., 1:, 0] = f[..., :-1, 1]
    vel[..., 1:, 2] = f[..., :-1, 2]
    root = torch.cumsum(qrot(q_inv, vel), dim=-2)
    root = torch.stack((root[..., 0], f[..., 3], root[..., 2]), dim=-1)  # (..., T, 3)
    ric = f[..., 4 : 4 + 3 * (num_joints - 1)].reshape(f.shape[:-1] + (num_joints - 1, 3))
    q_j = q_inv[..., None, :].expand(ric.shape[:-1] + (4,))
    joints = qrot(q_j, ric)
    joints = joints + (root * root.new_tensor([1.0, 0.0, 1.0]))[..., None, :]
    return torch.cat((root[..., None, :], joints), dim=-2)


def features_to_joints(features: np.ndarray | torch.Tensor, skeleton: Skeleton | None = None) -> np.ndarray:
    """Un-normalised features (T, F) → joints (T, J, 3) float32 (recover from ric).

    Computed by the NumPy twin :func:`pgr2m.data.recovery.features_to_joints_np` (the same float32 joints bit for
    bit, about 6× faster than the float64 torch path on one thread); :func:`features_to_joints_torch` stays for
    tensors in training and evaluation."""
    from pgr2m.data.recovery import features_to_joints_np

    arr = features.detach().cpu().numpy() if isinstance(features, torch.Tensor) else np.asarray(features)
    return features_to_joints_np(arr, None if skeleton is None else skeleton.num_joints)  # checks shape, finiteness
