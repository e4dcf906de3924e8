"""Forward kinematics, the rest pose and the child lists of a parent table, in NumPy float64 (torch-free).

The NumPy twin of :mod:`pgr2m.geometry.kinematics` for the paths that must not import torch (export, the rig,
realising generated joints); ``tests/geometry/test_kinematics.py`` checks the two against each other. Conventions as in
:mod:`pgr2m.geometry.rotations`: quaternions (w, x, y, z); parents come before their children (``parents[j] <
j``); a root has parent −1.

Shapes: T frames, J joints; ``(T, J, 4)`` local rotations, ``(T, J, 3)`` local translations, ``(J, 3)`` rest
offsets (bone vectors parent → joint in the parent's frame).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pgr2m.geometry.rotations_np import qmul, qrot

__all__ = ["children", "descendants", "rest_positions", "forward_kinematics_np"]


def children(parents: Sequence[int]) -> list[list[int]]:
    """List the child joints of each joint in joint order: ``children(parents)[j]`` holds each k with parents[k] = j."""
    out: list[list[int]] = [[] for _ in parents]
    for k, p in enumerate(parents):
        if p >= 0:
            out[p].append(k)
    return out


def descendants(parents: Sequence[int], j: int) -> list[int]:
    """List every joint below joint ``j`` (its children, theirs, …; not ``j``), in joint order."""
    kids = children(parents)
    out, todo = [], list(kids[j])
    while todo:
        k = todo.pop()
        out.append(k)
        todo.extend(kids[k])
    return sorted(out)


def rest_positions(offsets: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """Place the rest pose's joints (J, 3) from rest offsets (J, 3).

    A root sits at its own offset, every other joint at its parent's position + its offset (rest rotations are
    the identity).
    """
    off = np.asarray(offsets, dtype=np.float64)
    out = np.zeros((len(parents), 3))
    for j, p in enumerate(parents):
        out[j] = off[j] if p < 0 else out[p] + off[j]
    return out


def forward_kinematics_np(
    local_rotations: np.ndarray, translations: np.ndarray, parents: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Compose local rotations (T, J, 4) and translations (T, J, 3) into world positions and rotations.

    Returns world positions (T, J, 3) and world rotations (T, J, 4); each joint = parent position + parent world
    rotation · its translation.
    """
    pos = np.empty(translations.shape, dtype=np.float64)
    rot = np.empty(local_rotations.shape, dtype=np.float64)
    for j, p in enumerate(parents):
        if p < 0:
            pos[:, j] = translations[:, j]
            rot[:, j] = local_rotations[:, j]
        else:
            pos[:, j] = pos[:, p] + qrot(rot[:, p], translations[:, j])
            rot[:, j] = qmul(rot[:, p], local_rotations[:, j])
    return pos, rot
