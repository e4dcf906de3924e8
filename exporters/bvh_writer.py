"""BVH: HIERARCHY (with End Sites) and MOTION, written from a :class:`~.rig.Rig`.

* Position channels (``Xposition Yposition Zposition``) on the root and on every joint whose translation is
  animated (a mocap ``Hips`` below a static root, the pelvis under a ground root) or that a BVH character's own
  file gives them (``Rig.position_channels``: its layout kept, the values its offsets), then the rotation channels
  in the chosen intrinsic order (``"ZXY"`` → ``Zrotation Xrotation Yrotation``, R = Rz·Rx·Ry, as
  :mod:`pgr2m.geometry.rotations`).
* Angles in degrees, unwrapped along time: of the two Euler solutions of each rotation the one nearest the
  previous frame is kept, shifted by whole turns, so curves never jump by 360° (or flip to the mirror
  solution).
* The root's OFFSET is its rest position (the rest pose standing on the floor, a character's root where its own
  file has it) and its position channels are its absolute position, as Blender's BVH exporter writes them and
  its importer, bvhio and assimp read them (each reads the channels alone: the walk's pelvis at frame 0 the
  motion's to 0.003 mm in Blender, 1 µm in assimp). With a zero OFFSET the rest pose Blender builds stood with
  its hips at the origin and its feet 0.9 m under the floor (an audit).
* Leaves end in an ``End Site`` half their bone's length further along the bone (a BVH character's rig keeps
  the file's own End Sites, ``Rig.end_sites``).
* Joint names with blanks get ``_`` instead (:func:`bvh_names`).
* Units and up axis are those of the rig (metres or centimetres, Y or Z up); frame time is 1/fps, written
  with 10 decimals so that importers recover the exact rate (1/30 s, not 0.0333333).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from pgr2m.exporters.rig import Rig
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.rotations_np import matrix_to_euler, quat_to_matrix

log = logging.getLogger(__name__)

__all__ = ["bvh_text", "bvh_names", "euler_curves", "END_SITE_RATIO"]

END_SITE_RATIO = 0.5  # End Site offset = this × the leaf's incoming bone


def euler_curves(rotations: np.ndarray, order: str) -> np.ndarray:
    """Continuous intrinsic Euler angles (T, J, 3) in radians for quaternions (T, J, 4) and ``order``.

    Frame 0 takes the principal solution (middle angle in [−90°, 90°]); each later frame takes whichever of
    the two solutions, shifted by multiples of 2π per angle, is nearest (L2) to the previous frame's angles.
    """
    m = quat_to_matrix(np.asarray(rotations, dtype=np.float64))
    e = matrix_to_euler(m, order)  # (T, J, 3)
    alt = np.stack((e[..., 0] + math.pi, math.pi - e[..., 1], e[..., 2] + math.pi), axis=-1)
    out = np.empty_like(e)
    out[0] = e[0]
    two_pi = 2 * math.pi
    for t in range(1, e.shape[0]):
        prev = out[t - 1]
        best = None
        best_d = None
        for cand in (e[t], alt[t]):
            c = cand + two_pi * np.round((prev - cand) / two_pi)
            d = ((c - prev) ** 2).sum(-1)
            if best is None:
                best, best_d = c, d
            else:
                take = d < best_d - 1e-12
                best = np.where(take[:, None], c, best)
                best_d = np.where(take, d, best_d)
        out[t] = best
    return out


def bvh_names(names: tuple[str, ...] | list[str]) -> list[str]:
    """Joint names as a BVH can carry them: blanks become ``_`` (3ds Max's ``Bip01 L Thigh`` → ``Bip01_L_Thigh``).

    A BVH names a joint by the rest of its line, and readers split it at the first blank: bvhio read a Biped's
    59 joints all as "Bip01" (an audit); Blender's importer does the same renaming. A name that then collides
    gets a number."""
    out: list[str] = []
    for n in names:
        name = "_".join(str(n).split()) or "joint"
        base, k = name, 1
        while name in out:
            k += 1
            name = f"{base}_{k}"
        out.append(name)
    return out


def _fmt(x: float) -> str:
    s = f"{x:.6f}"
    return "0.000000" if s == "-0.000000" else s


def bvh_text(rig: Rig, rotation_order: str = "ZXY") -> str:
    """Write the BVH file for ``rig`` as text; ``rotation_order`` is one of pgr2m.geometry.rotations.EULER_ORDERS."""
    order = rotation_order.upper()
    rot_channels = " ".join(f"{axis}rotation" for axis in order)
    children = child_lists(rig.parents)
    roots = [k for k, p in enumerate(rig.parents) if p < 0]
    if len(roots) != 1 or roots[0] != 0:
        raise ValueError("BVH needs exactly one root joint, joint 0")
    moving = set(rig.animated_translation) | {0} | set(rig.position_channels)
    lines: list[str] = ["HIERARCHY"]
    channel_joints: list[int] = []  # depth-first order of joints = order of the channels in each frame line

    names = bvh_names(rig.joint_names)
    renamed = [(a, b) for a, b in zip(rig.joint_names, names, strict=True) if a != b]
    if renamed:
        log.warning("BVH joint names cannot hold blanks: %r is written %r%s", *renamed[0],
                    f" (and {len(renamed) - 1} more)" if len(renamed) > 1 else "")

    def emit(k: int, depth: int) -> None:
        pad = "\t" * depth
        off = rig.offsets[k]
        lines.append(f"{pad}{'ROOT' if k == 0 else 'JOINT'} {names[k]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {_fmt(off[0])} {_fmt(off[1])} {_fmt(off[2])}")
        if k in moving:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        channel_joints.append(k)
        for c in children[k]:
            emit(c, depth + 1)
        if not children[k]:
            end = (
                rig.offsets[k] * END_SITE_RATIO if k != 0 else np.array([0.0, 0.1 / rig.meters_per_unit, 0.0])
            )
            if rig.end_sites is not None and np.isfinite(rig.end_sites[k]).all():
                end = rig.end_sites[k]                  # a BVH character's own
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {_fmt(end[0])} {_fmt(end[1])} {_fmt(end[2])}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    angles = np.degrees(euler_curves(rig.rotations, order))  # (T, J, 3)
    frame_values = np.concatenate(
        [
            np.concatenate((rig.translations[:, k], angles[:, k]), axis=1) if k in moving else angles[:, k]
            for k in channel_joints
        ],
        axis=1,
    )  # (T, 3J + 3 per translating joint), in channel order
    frame_values = np.where(np.abs(frame_values) < 5e-7, 0.0, frame_values)  # no "-0.000000"
    lines.append("MOTION")
    lines.append(f"Frames: {rig.num_frames}")
    lines.append(f"Frame Time: {1.0 / rig.fps:.10f}")
    fmt = " ".join(["%.6f"] * frame_values.shape[1])
    lines.extend(fmt % tuple(row) for row in frame_values.tolist())
    return "\n".join(lines) + "\n"
