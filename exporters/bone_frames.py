"""Joint frames along the bones: the rig turned so that each joint's +Y points down its bone.

A rig from :func:`.rig.build_rig` has BVH's frames: every joint's rest rotation is the identity, its axes the
world's. Tools that draw a bone from its joint's own +Y — Blender's glTF, USD and FBX importers put the bone's
tail there — then drew the thighs and shins up into the torso (180° off) and the feet, collars and arms across
(90°): every joint in its place, the rig unreadable (an audit, Blender 5.0.1). :func:`bone_frames` turns each
joint's frame once, at rest: its +Y towards the child that best continues its bone (the nearest to its parent's
bone's direction; for the root, to up), a leaf's along its own bone, each frame turned from its parent's by the
shortest arc, so the frames do not twist along a chain.

A bone whose child translates (a ground root's pelvis, a mocap root's hips) points 2e-3 rad past that child
(:data:`PAST_CHILD_RAD`, 2 mm per metre, about the joint's own X). A child exactly at its parent's tail is one
Blender's FBX importer connects to it, dropping the child's location keys; and a bone pointing straight down
(a Bandai Namco root 3.9 cm under its ground root) is where Blender's bone roll is ill-defined, so the root's
4 m of travel came back up to 0.8 mm off through FBX — 0.4 mm with the bone 1e-4 rad past its child, 0.003 mm
at 2e-3 (``tools/blender_interop.py --fbx``).

Nothing moves: with O the joints' rest world rotations and p a joint's parent, the local rotations become
O_p⁻¹ · R · O_j and the local translations O_p⁻¹ · t, so every joint's world position, and every skinned vertex
(the inverse bind matrices carry O), is where it was. BVH keeps identity frames (its rest pose is zero rotations
by definition, and readers draw its bones from the offsets).

Shapes: T frames, J joints; quaternions (w, x, y, z), as :mod:`pgr2m.geometry.rotations`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pgr2m.exporters.rig import Rig, parent_rotations
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.rotations_np import qbetween, qfix, qinv, qmul, qrot

__all__ = ["rest_frames", "bone_frames", "PAST_CHILD_RAD"]

PAST_CHILD_RAD = 2e-3   # a bone to a translating child points this far past it (about the joint's own X)
_Y = np.array([0.0, 1.0, 0.0])
_MIN_BONE = 1e-9


def rest_frames(rest: np.ndarray, parents: Sequence[int], up: np.ndarray, translating: Sequence[int] = ()
                ) -> np.ndarray:
    """(J, 4) rest world rotations whose +Y points down each joint's bone, for a rest pose ``rest`` (J, 3).

    Parents come before their children (as in every rig). ``up`` (3,) is the output's up axis: the root's
    bone is the one nearest to it. A bone to one of the ``translating`` joints points :data:`PAST_CHILD_RAD`
    past it."""
    rest = np.asarray(rest, dtype=np.float64)
    kids = child_lists(parents)
    frames = np.zeros((len(parents), 4))
    frames[:, 0] = 1.0
    for j, p in enumerate(parents):
        incoming = rest[j] - rest[p] if p >= 0 else np.asarray(up, dtype=np.float64)
        if np.linalg.norm(incoming) < _MIN_BONE:                 # a joint on its parent: the parent's bone
            incoming = qrot(frames[p], _Y) if p >= 0 else np.asarray(up, dtype=np.float64)
        incoming = incoming / np.linalg.norm(incoming)
        bones = [(c, rest[c] - rest[j]) for c in kids[j]]
        bones = [(c, b / np.linalg.norm(b)) for c, b in bones if np.linalg.norm(b) >= _MIN_BONE]
        child, along = max(bones, key=lambda cb: float(cb[1] @ incoming)) if bones else (-1, incoming)
        base = frames[p] if p >= 0 else frames[j]
        frames[j] = qmul(qbetween(qrot(base, _Y), along), base)
        if child in translating:                                  # not exactly at the tail: see the module doc
            frames[j] = qmul(frames[j], np.array([np.cos(PAST_CHILD_RAD / 2), np.sin(PAST_CHILD_RAD / 2), 0.0, 0.0]))
    return frames


def bone_frames(rig: Rig) -> Rig:
    """Return ``rig`` with each joint's frame along its bone (:func:`rest_frames`); its joints do not move.

    A rig that already has rest frames (a character's own) is returned as it is."""
    if rig.rest_rotations is not None:
        return rig
    up = np.array([0.0, 0.0, 1.0]) if rig.up_axis == "Z" else _Y
    o = rest_frames(rig.rest_world_positions(), rig.parents, up, rig.animated_translation)  # (J, 4) world, rest
    inv_parent = qinv(parent_rotations(o, rig.parents))
    t = rig.num_frames
    rotations = qmul(qmul(np.broadcast_to(inv_parent, (t, *inv_parent.shape)), rig.rotations),
                     np.broadcast_to(o, (t, *o.shape)))
    translations = rig.translations.astype(np.float64).copy()
    offsets = rig.offsets.astype(np.float64).copy()
    child = np.array([p >= 0 for p in rig.parents])                           # a root's translation is world
    translations[:, child] = qrot(np.broadcast_to(inv_parent[child], (t, int(child.sum()), 4)),
                                  translations[:, child])
    offsets[child] = qrot(inv_parent[child], offsets[child])
    rotations = qfix(rotations / np.linalg.norm(rotations, axis=-1, keepdims=True), axis=0, start_positive=True)
    return replace(rig, rotations=rotations, translations=translations, offsets=offsets, rest_rotations=o)
