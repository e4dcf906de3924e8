"""Recover joints from HumanML3D features in NumPy float64, for the torch-free paths (render, export, posecodes).

The NumPy twin of :func:`pgr2m.data.features.features_to_joints` (the official recover-from-ric): the root's yaw
is the running sum of the per-frame yaw velocity (feature 0), its ground-plane path the running sum of the
heading-local root velocities (features 1–2) turned back to the world, its height feature 3; the other J − 1
joints are their root-relative, heading-local positions (features 4 … 3J) turned back and moved with the root.
``tests/test_torch_free.py`` checks that both give the same float32 joints, bit for bit.

Shapes: T frames, F = 12J − 1 features, J joints.
"""

from __future__ import annotations

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.rotations_np import qinv, qrot
from pgr2m.geometry.skeleton import skeleton_for_joints

__all__ = ["features_to_joints_np"]


def features_to_joints_np(features: np.ndarray, num_joints: int | None = None) -> np.ndarray:
    """Un-normalised features (T, F) → joints (T, J, 3) float32; J from F = 12J − 1 unless given."""
    f = np.asarray(features)
    if f.ndim != 2:
        raise InputError(f"features must have shape (T, F); got {tuple(f.shape)}")
    if num_joints is None:
        if (f.shape[1] + 1) % 12:
            raise InputError(f"feature width {f.shape[1]} is not 12J − 1 (263 for HumanML3D, 251 for KIT-ML)")
        num_joints = skeleton_for_joints((f.shape[1] + 1) // 12).num_joints
    if f.shape[1] != 12 * num_joints - 1:
        raise InputError(f"features have width {f.shape[1]}; expected {12 * num_joints - 1} for {num_joints} joints")
    if not np.isfinite(f).all():
        raise InputError("features contain NaN or inf values")
    f = f.astype(np.float64)
    yaw_half = np.concatenate((np.zeros(1), np.cumsum(f[:-1, 0])))  # (T,)
    zero = np.zeros_like(yaw_half)
    q_inv = qinv(np.stack((np.cos(yaw_half), zero, np.sin(yaw_half), zero), axis=-1))  # (T, 4)
    vel = np.zeros((f.shape[0], 3))
    vel[1:, 0] = f[:-1, 1]
    vel[1:, 2] = f[:-1, 2]
    root = np.cumsum(qrot(q_inv, vel), axis=0)  # (T, 3)
    root = np.stack((root[:, 0], f[:, 3], root[:, 2]), axis=-1)
    ric = f[:, 4 : 4 + 3 * (num_joints - 1)].reshape(f.shape[0], num_joints - 1, 3)  # (T, J − 1, 3)
    joints = qrot(np.broadcast_to(q_inv[:, None, :], ric.shape[:-1] + (4,)), ric)
    joints = joints + (root * np.array([1.0, 0.0, 1.0]))[:, None, :]
    return np.concatenate((root[:, None, :], joints), axis=1).astype(np.float32)
