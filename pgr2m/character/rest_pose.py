"""A character's rest pose made usable for a transfer: standing, facing +Z, and where its file places it.

:func:`standing_rest` gives a character whose zero pose is not a standing figure (a mocap file's first frame
mid-step, or lying down) a rest pose that stands: its file's frame with both feet lowest, turned to face +Z
(:func:`facing_forward`). :func:`placement` reads where the file puts its character (a glTF armature node, a USD
Skeleton prim's transform) as a turn about +Y and a move, and :func:`moved` applies one to a rest pose, so that a
motion is transferred in the character's own place.

Shapes: J character joints, N poses; positions (…, J, 3) metres, rotations (w, x, y, z).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import torch

from pgr2m.character.skeleton import Character
from pgr2m.geometry.rotations import matrix_to_quat, qmul

__all__ = ["stands", "facing_forward", "flattest", "standing_rest", "placement", "moved"]

log = logging.getLogger(__name__)

def stands(rest: np.ndarray, cmap: dict[str, int]) -> bool:
    """Whether a rest pose (J, 3) is a standing figure: both legs (hip → ankle) point away from the spine."""
    top = next((cmap[n] for n in ("neck", "head", "spine3", "spine2", "spine1") if n in cmap), None)
    if top is None:
        return True
    up = rest[top] - rest[cmap["pelvis"]]
    up = up / max(np.linalg.norm(up), 1e-9)
    for s in ("left", "right"):
        leg = rest[cmap[f"{s}_ankle"]] - rest[cmap[f"{s}_hip"]]
        if float(leg @ up) > -0.7 * np.linalg.norm(leg):
            return False
    return True


def facing_forward(ch: Character, pose: np.ndarray, cmap: dict[str, int]) -> np.ndarray:
    """Return a file's first frame ``pose`` (J, 3) as a rest pose: its figure turned to face +Z.

    The figure (the pelvis and every joint below it) is turned about +Y through the pelvis so that the hips face
    +Z, as a bind pose does (a take's first frame faces wherever the take began). It is left where it stands:
    moved over its root, the pelvis stood straight above the root joint, and Blender's FBX importer then
    connects the two bones, so the pelvis's location keys — the root motion — are ignored (the body walked in
    place at the origin)."""
    pel = cmap["pelvis"]
    above = ch.ancestors(pel)
    figure = [j for j in range(ch.num_joints) if j not in above]
    across = pose[cmap["left_hip"]] - pose[cmap["right_hip"]]                   # the body's left, along the floor
    phi = np.arctan2(across[2], across[0])             # the turn about +Y that takes it to +X (facing +Z)
    c, s_ = np.cos(phi), np.sin(phi)
    turn = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    out = pose.copy()
    out[figure] = (pose[figure] - pose[pel]) @ turn.T + pose[pel]
    return out


def flattest(poses: np.ndarray, cmap: dict[str, int]) -> int | None:
    """Return the pose (of N, J, 3) standing with both feet lowest (ankles, toes; the first of any within 5 mm)."""
    feet = [cmap[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot") if n in cmap]
    ok = [i for i in range(len(poses)) if stands(poses[i], cmap)]
    if not ok:
        return None
    height = poses[ok][:, feet, 1].sum(axis=1)                                   # (n,)
    return ok[int(np.flatnonzero(height <= height.min() + 0.005)[0])]


def standing_rest(ch: Character, cmap: dict[str, int]) -> tuple[Character, bool]:
    """Return ``ch`` with a standing rest pose, and whether that is one of its file's frames.

    Its own, or, where its zero pose is not one, its file's frame that stands with both feet on the floor (the
    first frame if it does).

    A take's first frame may be mid-step: read as the rest pose, its lifted foot was the character's "flat" foot,
    and a take put back on its own skeleton came out 4.3 cm high, the lifted side's toes 6 cm up, all through the
    take (an audit: a Bandai Namco dataset-2 walk)."""
    if stands(ch.rest_positions, cmap):
        return ch, False
    poses = [] if ch.poses is None else list(ch.poses)               # the file's frames, its first frame first
    best = flattest(np.asarray(poses, dtype=np.float64), cmap) if poses else None
    if best is not None:
        # (as a mocap file's is, Bandai Namco's: expected, so said at info level, not a warning on every edit of
        # a take, whose own skeleton is written from its own OFFSETs)
        log.info("%s: the skeleton's zero pose is not a standing figure; using a frame of the file that stands on "
                 "both feet as its rest (bind) pose", ch.name)
        return replace(ch, rest_positions=facing_forward(ch, np.asarray(poses[best], dtype=np.float64), cmap)), True
    log.warning("%s: the rest pose is not a standing figure (legs not below the spine): expect a poor "
                "transfer; give the character in a T-pose or A-pose", ch.name)
    return ch, False


def placement(ch: Character) -> tuple[np.ndarray, np.ndarray] | None:
    """Return where the file places its character: a turn about +Y (3, 3) and a move (3,); None: nowhere.

    Those of the skeleton's root joint's non-joint ancestors (a glTF ``Armature`` node: Blender's armature
    object), or a USD Skeleton prim's own transform (and its ancestors'). The scale and any tilt of those are the
    rest pose's (a 0.01-scaled armature over centimetres, a Z-up rig turned upright); only the turn about the
    vertical and the move place it on the floor."""
    if ch.gltf is not None and len(ch.gltf.base_world):
        base = np.asarray(ch.gltf.base_world[0], dtype=np.float64)       # (4, 4) the root joint's parent node
    elif ch.placement is not None:
        base = np.asarray(ch.placement, dtype=np.float64)                # (4, 4) the Skeleton prim's frame
    else:
        return None
    m = base[:3, :3]
    ahead, side = m @ np.array([0.0, 0.0, 1.0]), m @ np.array([1.0, 0.0, 0.0])
    # the turn about +Y from whichever axis stays nearer the floor: a Z-up rig turned upright (a tilt about X, as
    # Blender's FBX import of a Mixamo rig has) points its +Z straight up, its +X not
    if np.hypot(ahead[0], ahead[2]) >= np.hypot(side[0], side[2]):
        yaw = float(np.arctan2(ahead[0], ahead[2]))
    elif np.hypot(side[0], side[2]) > 1e-6:
        yaw = float(np.arctan2(-side[2], side[0]))
    else:
        yaw = 0.0
    move = base[:3, 3].copy()
    if abs(yaw) < 1e-9 and np.abs(move).max() < 1e-9:
        return None
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), move


def moved(ch: Character, turn: np.ndarray, move: np.ndarray) -> Character:
    """Return the character with its rest pose turned by ``turn`` (3, 3) about the origin, then moved by ``move``."""
    q = matrix_to_quat(torch.from_numpy(turn)).numpy()
    rot = qmul(torch.from_numpy(np.broadcast_to(q, ch.rest_rotations.shape).copy()),
               torch.from_numpy(ch.rest_rotations.astype(np.float64))).numpy()
    return replace(ch, rest_positions=ch.rest_positions @ turn.T + move, rest_rotations=rot)
