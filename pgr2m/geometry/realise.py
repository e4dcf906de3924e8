"""Realising joints on a rig: project joint positions onto what a rig can reproduce.

A rig has rigid bones, one rest offset per bone and rotations only.

A decoder predicts every joint's position independently (the RIC features of the paper's motion
representation), so even with the canonical bone lengths the angles between the bones that leave the pelvis
(hips, spine) and the chest (neck, collars) drift by 10–16° over a clip, while a rig keeps one offset per bone.
:func:`realise` runs the rig fit (:func:`pgr2m.geometry.ik.solve_ik`) and returns its forward kinematics: the
positions every exporter then reproduces exactly, so what ``generate`` writes and what the files hold are the
same. Positions that are already a rig's are returned unchanged (to float precision).

Shapes: T frames, J joints; positions (T, J, 3) metres, Y up.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from pgr2m.geometry.ik import _T2M_NAMES, _T2M_PARENTS, solve_ik
from pgr2m.geometry.kinematics_np import forward_kinematics_np

__all__ = ["Realised", "realise", "realise_joints"]


class Realised(NamedTuple):
    """Joints a rig reproduces, and how far each joint had to move to get there."""

    positions: np.ndarray  # (T, J, 3) float32, the rig's forward kinematics
    moved_m: np.ndarray  # (J,) the largest distance any frame's joint moved, metres


def realise_joints(
    positions: np.ndarray,
    parents: Sequence[int] = _T2M_PARENTS,
    joint_names: Sequence[str] = _T2M_NAMES,
    fps: float = 20.0,
    rest_frames: np.ndarray | None = None,
) -> Realised:
    """Project (T, J, 3) positions onto the rig fitted to them (T2M by default) → :class:`Realised`.

    ``rest_frames`` (T,) bool: fit the rig on these frames only (a rig's frames kept beside changed ones:
    the rig stays theirs); None: on all."""
    pos = np.asarray(positions, dtype=np.float64)
    ik = solve_ik(pos, parents, joint_names, fps, rest_frames)
    fk, _ = forward_kinematics_np(ik.local_rotations, ik.translations, tuple(parents))
    moved = np.linalg.norm(fk - pos, axis=-1).max(axis=0)
    return Realised(fk.astype(np.float32), moved)


def realise(
    positions: np.ndarray,
    parents: Sequence[int] = _T2M_PARENTS,
    joint_names: Sequence[str] = _T2M_NAMES,
    fps: float = 20.0,
    rest_frames: np.ndarray | None = None,
) -> np.ndarray:
    """(T, J, 3) → (T, J, 3) float32: the positions a rig reproduces exactly (see :func:`realise_joints`)."""
    return realise_joints(positions, parents, joint_names, fps, rest_frames).positions
