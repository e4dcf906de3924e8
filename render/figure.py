"""A mannequin figure of the stage: one rigid capsule per bone, posed per frame by instancing.

A figure is one rigid capsule per bone (parent → child joint), capsules across the hips and the shoulders, a head
sphere and a nose, each a pyrender instance whose 4×4 matrix is set every frame: the capsule's +Z axis is turned
onto the bone, its length scaled to the bone's length in that frame (the stage, :mod:`pgr2m.render.scene`, holds
the figures, the floor, the lights and the shadows). Its body — radii, the cross bars, head and nose — is the
exporters' mannequin's (:mod:`pgr2m.exporters.mannequin`). ``--highlight`` names joints or body parts
(:data:`BODY_PARTS`) whose bones are tinted.

Conventions are :mod:`pgr2m.geometry.rotations`' (Y up, metres). Colours are floats 0–1 (pyrender reads ints as
0–255). Shapes: T frames, J joints, N instances.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pgr2m.exporters.mannequin import CROSS_BARS, HEAD_LIFT, HEAD_RADIUS_M, NOSE, T2M_BONE_RADIUS_M
from pgr2m.render.backend import select_backend
from pgr2m.render.shadow import Casters

if TYPE_CHECKING:
    from pgr2m.render.scene import StageConfig

__all__ = ["Figure", "FigureStyle", "BODY_PARTS", "bone_list", "expand_parts"]

# body parts for --highlight, by T2M joint name; a bone is tinted when its child joint is in the set
BODY_PARTS: dict[str, tuple[str, ...]] = {
    "left_arm": ("left_collar", "left_shoulder", "left_elbow", "left_wrist"),
    "right_arm": ("right_collar", "right_shoulder", "right_elbow", "right_wrist"),
    "left_leg": ("left_hip", "left_knee", "left_ankle", "left_foot"),
    "right_leg": ("right_hip", "right_knee", "right_ankle", "right_foot"),
    "spine": ("spine1", "spine2", "spine3", "neck"),
    "head": ("head",),
}


BODY_PARTS["arms"] = BODY_PARTS["left_arm"] + BODY_PARTS["right_arm"]


BODY_PARTS["hands"] = ("left_elbow", "left_wrist", "right_elbow", "right_wrist")


BODY_PARTS["legs"] = BODY_PARTS["left_leg"] + BODY_PARTS["right_leg"]


BODY_PARTS["torso"] = BODY_PARTS["spine"] + ("left_collar", "right_collar", "left_hip", "right_hip")


_T2M_RADIUS = T2M_BONE_RADIUS_M  # capsule radius (m) per child joint of a T2M bone


_HEAD_RADIUS = HEAD_RADIUS_M


def expand_parts(names: Sequence[str], joint_names: Sequence[str],
                 aliases: Mapping[str, str] | None = None) -> frozenset[str]:
    """Joint names from joint and/or body-part names (``arms``, ``left_leg`` …); raises on unknown names.

    ``aliases``: T2M joint name → the rig's own, for a rig whose joints are not T2M's (a Bandai Namco take: its
    import profile's names, :func:`pgr2m.data.retarget.part_aliases`); a body part is then found on it."""
    from pgr2m.errors import InputError

    aliases = aliases or {}
    out: set[str] = set()
    for n in names:
        n = n.strip()
        if not n:
            continue
        if n in BODY_PARTS:
            got = [j for j in BODY_PARTS[n] if j in joint_names] or [aliases[j] for j in BODY_PARTS[n] if j in aliases]
            if not got:
                raise InputError(f"--highlight: body part {n!r} has no joint on this skeleton (its joints: "
                                 f"{', '.join(joint_names)}); name the joints instead")
            out.update(got)
        elif n in joint_names:
            out.add(n)
        else:
            raise InputError(
                f"--highlight: {n!r} is neither a joint nor a body part; body parts: "
                f"{', '.join(sorted(BODY_PARTS))}; joints: {', '.join(joint_names)}"
            )
    return frozenset(out)


@dataclass(frozen=True)
class FigureStyle:
    """How one figure is drawn: body colour, tinted joints (edited parts), ghost alpha (< 1: translucent)."""

    color: tuple[float, float, float] = (0.30, 0.52, 0.80)
    highlight: frozenset[str] = frozenset()
    highlight_color: tuple[float, float, float] = (0.92, 0.16, 0.16)
    alpha: float = 1.0
    trail: bool = False


def bone_list(parents: Sequence[int]) -> list[tuple[int, int]]:
    """(parent, child) joint pairs, one per non-root joint."""
    return [(p, j) for j, p in enumerate(parents) if p >= 0]


def _z_to_dirs(d: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) taking +Z onto unit directions d (N, 3) (Rodrigues; a half turn about X for −Z)."""
    n = d.shape[0]
    c = d[:, 2]
    v = np.stack((-d[:, 1], d[:, 0], np.zeros(n)), axis=1)  # z × d
    k = np.zeros((n, 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -v[:, 2], v[:, 1]
    k[:, 1, 0], k[:, 1, 2] = v[:, 2], -v[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -v[:, 1], v[:, 0]
    denom = np.where(c > -0.9999, 1.0 + c, 1.0)
    r = np.eye(3)[None] + k + (k @ k) / denom[:, None, None]
    flip = c <= -0.9999
    if flip.any():
        r[flip] = np.diag([1.0, -1.0, -1.0])
    return r


class Figure:
    """One posed mannequin: positions (T, J, 3) already placed in the stage (offset applied), and a style.

    Drawn by instancing: per colour group one unit cylinder (bones) and one unit sphere (joints, the head), each
    instance a 4×4 matrix (rotation × radius/length scale + translation) recomputed per frame, so a figure is a
    handful of draw calls whatever its joint count.
    """

    def __init__(
        self,
        positions: np.ndarray,
        joint_names: Sequence[str],
        parents: Sequence[int],
        style: FigureStyle,
        config: StageConfig,
    ) -> None:
        select_backend()  # before pyrender (and OpenGL) is first imported
        import pyrender
        import trimesh

        self.positions = np.asarray(positions, dtype=np.float64)  # (T, J, 3)
        self.style = style
        names = list(joint_names)
        j = len(names)
        cross = [(names.index(a), names.index(b), r) for a, b, r in CROSS_BARS if a in names and b in names]
        self.bones = bone_list(parents) + [(a, b) for a, b, _ in cross]
        cross_radius = {b: r for _, b, r in cross}
        self._p = np.array([b[0] for b in self.bones], dtype=int)
        self._c = np.array([b[1] for b in self.bones], dtype=int)
        lengths = np.linalg.norm(self.positions[:, self._c] - self.positions[:, self._p], axis=-1)  # (T, B)
        rest = np.maximum(np.median(lengths, axis=0), 1e-3) if len(self.bones) else np.zeros(0)
        self.bone_radius = np.array(
            [
                cross_radius[c] if k >= len(self.bones) - len(cross)
                else _T2M_RADIUS.get(names[c], float(np.clip(0.16 * length, 0.03, 0.09)))
                for k, (c, length) in enumerate(zip(self._c, rest, strict=True))
            ]
        )
        # a joint's sphere is as thick as the thickest bone touching it (a smooth capsule chain)
        jr = np.full(j, 0.04)
        for (p, c), r in zip(self.bones[: len(self.bones) - len(cross)], self.bone_radius, strict=False):
            jr[c] = max(jr[c], r) if jr[c] != 0.04 else r
            jr[p] = max(jr[p], r)
        for n in ("left_wrist", "right_wrist"):
            if n in names:
                jr[names.index(n)] = 0.045  # a hand
        # a sphere as wide as the capsule pokes its facets through the capsule's flat sides in a serrated line;
        # shrunk to the capsule's inner radius (the face midpoints, cos(π / sections)) it stays inside
        self.joint_radius = jr * np.cos(np.pi / config.capsule_sections)
        # a joint's sphere casts no shadow of its own where a bone ending at it is at least as thick: that bone's
        # capsule (round ends of its radius) covers the sphere's silhouette, the penumbra included
        covered = np.zeros(j, dtype=bool)
        for (p, c), r in zip(self.bones, self.bone_radius, strict=True):
            covered[p] |= r >= self.joint_radius[p]
            covered[c] |= r >= self.joint_radius[c]
        self._shadow_joints = np.flatnonzero(~covered)
        self.head = names.index("head") if "head" in names else None
        self._head_parent = next((p for p, c in self.bones if c == self.head), None)
        # the nose shows the facing: forward = (body's left) × up, the left from the hip and shoulder lines
        sides = [(names.index(f"left_{n}"), names.index(f"right_{n}")) for n in ("hip", "collar")
                 if f"left_{n}" in names and f"right_{n}" in names]
        self._sides = sides if self.head is not None else []

        base = np.array(style.color, dtype=np.float64)
        hl = np.array(style.highlight_color, dtype=np.float64)

        def group(name: str) -> int:  # 0 body, 1 body's left (a shade darker), 2 highlighted
            return 2 if name in style.highlight else 1 if name.startswith("left") else 0

        colours = (base, base * 0.84, hl)
        self._bone_group = np.array([group(names[c]) for c in self._c], dtype=int)
        self._joint_group = np.array([group(n) for n in names], dtype=int)
        alpha = float(style.alpha)
        mode = "BLEND" if alpha < 1.0 else "OPAQUE"
        cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=config.capsule_sections)
        cyl.apply_translation([0.0, 0.0, 0.5])
        sph = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        head_sph = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        self._prims: list[tuple[object, str, int]] = []  # (primitive, 'bone' | 'joint' | 'head', group)
        prims = []
        for g, rgb in enumerate(colours):
            mat = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[*np.clip(rgb, 0, 1).tolist(), alpha],
                metallicFactor=0.0,
                roughnessFactor=0.72,
                alphaMode=mode,
            )
            for kind, tm in (("bone", cyl), ("joint", sph), ("head", head_sph)):
                count = self._count(kind, g)
                if count == 0:
                    continue
                m = pyrender.Mesh.from_trimesh(
                    tm, material=mat, smooth=True, poses=np.tile(np.eye(4), (count, 1, 1))
                )
                prim = m.primitives[0]
                self._prims.append((prim, kind, g))
                prims.append(prim)
        self.mesh = pyrender.Mesh(prims)
        self.nodes = [pyrender.Node(mesh=self.mesh, matrix=np.eye(4))]
        self.set_frame(0)

    def _count(self, kind: str, g: int) -> int:
        if kind == "bone":
            return int((self._bone_group == g).sum())
        if kind == "head":  # the head, and its nose
            return int(self.head is not None and self._joint_group[self.head] == g) * (1 + bool(self._sides))
        mask = self._joint_group == g
        if self.head is not None:
            mask[self.head] = False
        return int(mask.sum())

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.positions.shape[0])

    @property
    def triangles(self) -> int:
        """Triangles drawn per frame for this figure."""
        return int(sum(_faces(p) * p.poses.shape[0] for p, _, _ in self._prims))

    def instance_matrices(self, t: int) -> list[np.ndarray]:
        """Per primitive, its instance matrices (n, 4, 4) for frame ``t`` (clamped to the clip)."""
        t = min(max(t, 0), self.num_frames - 1)
        x = self.positions[t]  # (J, 3)
        seg = x[self._c] - x[self._p]
        length = np.maximum(np.linalg.norm(seg, axis=-1), 1e-6)
        bone = np.tile(np.eye(4), (len(self.bones), 1, 1))
        scale = np.stack((self.bone_radius, self.bone_radius, length), -1)  # (B, 3)
        bone[:, :3, :3] = _z_to_dirs(seg / length[:, None]) * scale[:, None, :]
        bone[:, :3, 3] = x[self._p]
        joint = np.tile(np.eye(4), (len(x), 1, 1))
        joint[:, :3, :3] = np.eye(3)[None] * self.joint_radius[:, None, None]
        joint[:, :3, 3] = x
        if self.head is not None:
            centre, fwd = self._head(x)
            head = np.eye(4)
            head[:3, :3] *= _HEAD_RADIUS
            head[:3, 3] = centre
            heads = [head]
            if fwd is not None:
                nose = np.eye(4)
                length = (NOSE[1] - NOSE[0]) * _HEAD_RADIUS
                nose[:3, :3] = _z_to_dirs(fwd[None])[0] * np.array([NOSE[2] * _HEAD_RADIUS] * 2 + [length])
                nose[:3, 3] = centre + fwd * ((NOSE[0] + NOSE[1]) / 2 * _HEAD_RADIUS)
                heads.append(nose)
        out = []
        not_head = np.ones(len(x), dtype=bool)
        if self.head is not None:
            not_head[self.head] = False
        for _prim, kind, g in self._prims:
            if kind == "bone":
                out.append(bone[self._bone_group == g])
            elif kind == "joint":
                out.append(joint[(self._joint_group == g) & not_head])
            else:
                out.append(np.stack(heads))
        return out

    def _head(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Return the head sphere's centre and the facing for joint positions x (J, 3).

        The centre is a little above the head joint, along neck → head; the facing is unit and horizontal, None
        without hips or shoulders.
        """
        up = x[self.head] - (x[self._head_parent] if self._head_parent is not None else x[self.head] - [0, 1, 0])
        up = up / max(np.linalg.norm(up), 1e-6)
        centre = x[self.head] + HEAD_LIFT * _HEAD_RADIUS * up
        if not self._sides:
            return centre, None
        left = sum((x[a] - x[b] for a, b in self._sides), np.zeros(3))
        fwd = np.cross(left, [0.0, 1.0, 0.0])
        return centre, fwd / max(np.linalg.norm(fwd), 1e-9)

    def shadow_casters(self, t: int) -> Casters:
        """Return the body as capsules for the planar shadow at frame ``t``.

        Bones (with the joints' spheres at their ends, so a bone is a capsule), joints, the head and the nose.
        """
        t = min(max(t, 0), self.num_frames - 1)
        x = self.positions[t]
        js = self._shadow_joints
        a, b, r = [x[self._p], x[js]], [x[self._c], x[js]], [self.bone_radius, self.joint_radius[js]]
        if self.head is not None:
            centre, fwd = self._head(x)
            a.append(centre[None])
            b.append(centre[None])
            r.append(np.array([_HEAD_RADIUS]))
            if fwd is not None:
                a.append((centre + NOSE[0] * _HEAD_RADIUS * fwd)[None])
                b.append((centre + NOSE[1] * _HEAD_RADIUS * fwd)[None])
                r.append(np.array([NOSE[2] * _HEAD_RADIUS]))
        return Casters(np.concatenate(a), np.concatenate(b), np.concatenate(r))

    def set_frame(self, t: int) -> None:
        """Pose the figure at frame ``t``; needs the renderer's context current once the figure was drawn."""
        from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glBufferSubData

        for (prim, _, _), mats in zip(self._prims, self.instance_matrices(t), strict=True):
            if prim._vaid is None:  # not uploaded yet: the first draw uploads these
                prim.poses = mats
                continue
            data = np.ascontiguousarray(np.transpose(mats, (0, 2, 1)), dtype=np.float32)
            glBindBuffer(GL_ARRAY_BUFFER, prim._buffers[1])  # pyrender's per-instance model-matrix buffer
            glBufferSubData(GL_ARRAY_BUFFER, 0, data.nbytes, data)
            glBindBuffer(GL_ARRAY_BUFFER, 0)


def _faces(prim) -> int:
    return int(prim.indices.shape[0] if prim.indices is not None else prim.positions.shape[0] // 3)
