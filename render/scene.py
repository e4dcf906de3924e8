"""The stage: mannequins posed per frame, a checkerboard floor, lights and shadows, as one pyrender scene.

A mannequin is one rigid capsule per bone (parent → child joint), capsules across the hips and the shoulders,
a head sphere and a nose, each a pyrender instance whose 4×4 matrix is set every frame: the capsule's +Z axis is
turned onto the bone, its length scaled to the bone's length in that frame. With 10 sections per capsule a
22-joint figure is ≈3k triangles, which keeps llvmpipe above 20 frames/s at 640×480. Its body — radii, the
cross bars, head and nose — is the exporters' mannequin's (:mod:`pgr2m.exporters.mannequin`), drawn by
instancing for speed instead of skinning: nothing is re-uploaded to OpenGL after the first frame.

Conventions are :mod:`pgr2m.geometry.rotations`' (Y up, metres). Colours are floats 0–1 (pyrender reads ints as 0–255).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pgr2m.exporters.mannequin import CROSS_BARS, HEAD_LIFT, HEAD_RADIUS_M, NOSE, T2M_BONE_RADIUS_M
from pgr2m.render.backend import select_backend
from pgr2m.render.floor import Floor
from pgr2m.render.shading import figure_program, route_programs
from pgr2m.render.shadow import Casters, LightFrame, shadow_mask, shadow_window

__all__ = ["StageConfig", "FigureStyle", "Figure", "Stage", "bone_list", "BODY_PARTS", "expand_parts"]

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
# the key light's direction (from above front-left: shadows fall behind-right of the figures)
KEY_LIGHT_DIRECTION = np.array([-0.45, -1.0, -0.55])


def expand_parts(names: Sequence[str], joint_names: Sequence[str]) -> frozenset[str]:
    """Joint names from joint and/or body-part names (``arms``, ``left_leg`` …); raises on unknown names."""
    from pgr2m.errors import InputError

    out: set[str] = set()
    for n in names:
        n = n.strip()
        if not n:
            continue
        if n in BODY_PARTS:
            out.update(BODY_PARTS[n])
        elif n in joint_names:
            out.add(n)
        else:
            raise InputError(
                f"--highlight: {n!r} is neither a joint nor a body part; body parts: "
                f"{', '.join(sorted(BODY_PARTS))}; joints: {', '.join(joint_names)}"
            )
    return frozenset(out)


@dataclass(frozen=True)
class StageConfig:
    """Look of the stage.

    Shadows: the figures' planar shadow on the floor along the key light (:mod:`pgr2m.render.shadow`), its edge
    ``shadow_softness_m`` wide.
    """

    shadows: bool = True
    capsule_sections: int = 10  # ≈3k triangles per 22-joint figure
    floor_tile_m: float = 0.5
    floor_colors: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.80, 0.81, 0.83),
        (0.64, 0.66, 0.69),
    )
    background: tuple[float, float, float] = (0.95, 0.96, 0.975)
    ambient: float = 0.38
    key_light: float = 3.2
    trail_color: tuple[float, float, float] = (0.85, 0.35, 0.15)
    shadow_softness_m: float = 0.03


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


def _trail_mesh(path_xz: np.ndarray, color: Sequence[float], width: float = 0.025):
    """Make a flat ribbon (2 triangles per step) just above the floor along a root path (T, 2)."""
    import pyrender

    p = np.asarray(path_xz, np.float64)
    keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-4]
    p = p[keep]
    if len(p) < 2:
        return None
    d = np.gradient(p, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    side = np.stack((-d[:, 1], d[:, 0]), 1) * width / 2
    left, right = p + side, p - side
    verts = np.empty((2 * len(p), 3), np.float32)
    verts[0::2, [0, 2]], verts[1::2, [0, 2]] = left, right
    verts[:, 1] = 0.004
    i = np.arange(len(p) - 1) * 2
    faces = np.concatenate([np.stack((i, i + 1, i + 2), 1), np.stack((i + 1, i + 3, i + 2), 1)]).astype(
        np.uint32
    )
    faces = np.concatenate([faces, faces[:, ::-1]])  # two-sided
    mat = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[*color, 1.0], metallicFactor=0.0, roughnessFactor=1.0
    )
    prim = pyrender.Primitive(
        positions=verts,
        normals=np.tile([0, 1, 0], (len(verts), 1)).astype(np.float32),
        indices=faces,
        material=mat,
    )
    return pyrender.Mesh([prim])


class _InsertionOrderedSet(set):
    """A set that iterates in insertion order (the operations pyrender uses on its node sets)."""

    def __init__(self) -> None:
        super().__init__()
        self._order: dict = {}

    def add(self, item) -> None:
        super().add(item)
        self._order[item] = None

    def remove(self, item) -> None:
        super().remove(item)
        del self._order[item]

    def discard(self, item) -> None:
        super().discard(item)
        self._order.pop(item, None)

    def __iter__(self):
        return iter(list(self._order))


class Stage:
    """One scene: figures, a floor under them all, lights, a camera; ``render(t, pose)`` → (H, W, 3)."""

    def __init__(
        self,
        figures: Sequence[Figure],
        width: int,
        height: int,
        yfov: float,
        config: StageConfig = StageConfig(),
        backend: str | None = None,
        still_camera: np.ndarray | None = None,
    ) -> None:
        self.backend = select_backend(backend)
        import pyrender

        self.config = config
        self.figures = list(figures)
        self.width, self.height = int(width), int(height)
        self.scene = pyrender.Scene(bg_color=[*config.background, 1.0], ambient_light=[config.ambient] * 3)
        # pyrender keeps mesh nodes in a set and sorts them by node distance (equal here): draw in insertion order
        # instead, so depth ties (a foot touching the floor) resolve the same way in every run
        self.scene._mesh_nodes = _InsertionOrderedSet()
        allpos = np.concatenate([f.positions.reshape(-1, 3) for f in self.figures])
        lo, hi = allpos.min(0), allpos.max(0)
        center_xz = np.array([(lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2])
        reach = float(np.hypot(hi[0] - lo[0], hi[2] - lo[2])) / 2  # the figures' radius on the floor
        half = reach + 9.0
        self._centre = (lo + hi) / 2
        frames = max(f.num_frames for f in self.figures)   # each frame's figures' centre (the fill's distance)
        now = np.stack([np.concatenate([f.positions[min(t, f.num_frames - 1)] for f in self.figures])
                        for t in range(frames)])                                           # (T, ΣJ, 3)
        self._centres = (now.min(axis=1) + now.max(axis=1)) / 2                             # (T, 3)
        self.floor = Floor(
            center_xz, half, reach + 1.5, config.floor_tile_m, config.floor_colors, roughness=0.95
        )
        self.scene.add(self.floor.mesh)
        self._trails: list[np.ndarray] = []  # the trails' points, for the multisampled box
        self._trail_prims = []
        for fig in self.figures:
            for node in fig.nodes:
                self.scene.add_node(node)
            if fig.style.trail:
                trail = _trail_mesh(fig.positions[:, 0, [0, 2]], config.trail_color)
                if trail is not None:
                    self.scene.add(trail)
                    self._trails.append(trail.primitives[0].positions.astype(np.float64))
                    self._trail_prims.append(trail.primitives[0])
        # key light from above front-left: shadows fall behind-right of the figures; a weak fill at the camera
        key = pyrender.DirectionalLight(color=np.ones(3), intensity=config.key_light)
        self.scene.add(key, pose=_look_dir(KEY_LIGHT_DIRECTION))
        self._light = LightFrame.of(KEY_LIGHT_DIRECTION)
        self._shadow_window = None
        if config.shadows:
            frames = max(f.num_frames for f in self.figures)
            self._casters = [
                _concat_casters([f.shadow_casters(t) for f in self.figures]) for t in range(frames)
            ]
            self._shadow_window = shadow_window(self._light, self._casters, config.shadow_softness_m)
        # the fill is a point light at the camera
        self.fill = pyrender.PointLight(color=np.ones(3), intensity=0.0)
        self.fill_node = self.scene.add(self.fill, pose=np.eye(4))
        self.camera = pyrender.PerspectiveCamera(
            yfov=yfov, aspectRatio=self.width / self.height, znear=0.05, zfar=200.0
        )
        self.camera_node = self.scene.add(self.camera, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.NONE
        self._renderer = pyrender.OffscreenRenderer(self.width, self.height)
        self.floor.attach(self._renderer._renderer)
        # the figures (and trails): untextured, metallic 0, the stage's two lights — the lean program shades them
        self._figure_program = figure_program()
        lean = [p for f in self.figures for p, _, _ in f._prims] + self._trail_prims
        route_programs(
            self._renderer._renderer,
            {id(p): self._figure_program for p in lean if p.texcoord_0 is None and p.color_0 is None},
        )
        self._renderer._renderer._configure_main_framebuffer()
        self._readback = _Readback(self._renderer._renderer)
        self._yfov = float(yfov)
        # a camera that does not move: the floor without figures or shadow is drawn once (``_background``), and a
        # frame redraws only the box of its figures and their shadow over it
        self._still_camera = None if still_camera is None else np.array(still_camera, np.float64)
        self._background: np.ndarray | None = None

    def render(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Frame ``t`` seen from ``camera_pose`` (4×4 camera-to-world, looks down −Z) → (H, W, 3) uint8."""
        self._renderer._platform.make_current()
        still = self._still_camera is not None and np.array_equal(camera_pose, self._still_camera)
        if still and self._background is None:
            self._background = self._render_background(camera_pose)
        for fig in self.figures:
            fig.set_frame(t)
        if self._shadow_window is not None:
            w = self._shadow_window
            tc = min(max(t, 0), len(self._casters) - 1)
            mask = shadow_mask(self._light, self._casters[tc], w, tc, self.config.shadow_softness_m)
            self.floor.set_shadow(mask, self._light, w.origin[tc], w.texel)
        self._set_lights(camera_pose, None if still else t)
        if still:
            return self._over_background(t, camera_pose)
        return self._two_pass(t, camera_pose)

    def _set_lights(self, camera_pose: np.ndarray, t: int | None = None) -> None:
        """Put the camera and its fill light at ``camera_pose``, the fill set for the figures of frame ``t``.

        The fill gives them the key light's 35 % (``t`` None: at the whole motion's centre, for a camera that does
        not move and a stage drawn once). Measured from the whole motion's centre, a camera following a 30 s walk
        40 m along lit the figure from 20 m away as from 4: the figure and the floor around it came out white."""
        self.scene.set_pose(self.camera_node, camera_pose)
        self.scene.set_pose(self.fill_node, camera_pose)
        centre = self._centre if t is None else self._centres[min(max(t, 0), len(self._centres) - 1)]
        d2 = float(np.sum((camera_pose[:3, 3] - centre) ** 2))
        self.fill.intensity = self.config.key_light * 0.35 * d2  # the key light's 35 % at the figures

    def _render_background(self, camera_pose: np.ndarray) -> np.ndarray:
        """Render the stage without its figures and without shadow, 4× multisampled over the whole frame."""
        from pyrender.constants import RenderFlags

        r = self._renderer._renderer
        self._set_lights(camera_pose)
        self.floor.set_shadow(None)
        shown = [(node.mesh, node.mesh.is_visible) for f in self.figures for node in f.nodes]
        for mesh, _ in shown:
            mesh.is_visible = False
        self._readback.box, self._readback.skip = (0, 0, self.width, self.height), False
        self._readback.crop = False
        try:
            color, _ = r.render(self.scene, self._flags | RenderFlags.OFFSCREEN)
        finally:
            for mesh, visible in shown:
                mesh.is_visible = visible
        return color

    def _over_background(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Render frame ``t`` of a still camera: the figures' and shadow's box, 4× multisampled, over the background.

        The rest of the frame is the background's: the same floor under the same lights, with nothing on it.
        """
        import OpenGL.GL as gl
        from pyrender.constants import RenderFlags

        box = self._figure_box(t, camera_pose, shadow=True, trails=False)
        if box is None:
            return self._background.copy()
        x0, y0, x1, y1 = box
        self._readback.box, self._readback.skip, self._readback.crop = box, False, True
        gl.glEnable(gl.GL_SCISSOR_TEST)
        gl.glScissor(x0, self.height - y1, x1 - x0, y1 - y0)
        try:
            inside, _ = self._renderer._renderer.render(self.scene, self._flags | RenderFlags.OFFSCREEN)
        finally:
            gl.glDisable(gl.GL_SCISSOR_TEST)
        out = self._background.copy()
        out[y0:y1, x0:x1] = inside
        return out

    def _two_pass(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Render the frame without multisampling, then with 4× multisampling inside the figures' box only.

        The second pass is resolved over the first. Away from the figures nothing has an edge to smooth (the
        floor's tiles are texels, it fades into the background), and multisampling the whole frame — clearing,
        shading per sample and resolving four samples a pixel — was ≈ 55 % of a 960×960 frame on llvmpipe.
        """
        import OpenGL.GL as gl
        from pyrender.constants import RenderFlags

        r = self._renderer._renderer
        flags = self._flags | RenderFlags.OFFSCREEN
        ms = r._main_fb_ms
        box = self._figure_box(t, camera_pose)
        r._main_fb_ms, self._readback.box = r._main_fb, None  # pass 1: into the single-sample buffer
        self._readback.crop = False
        self._readback.skip = box is not None
        try:
            color, _ = r.render(self.scene, flags)
        finally:
            r._main_fb_ms = ms
        if box is None:
            return color
        x0, y0, x1, y1 = box
        gl.glEnable(gl.GL_SCISSOR_TEST)
        gl.glScissor(x0, self.height - y1, x1 - x0, y1 - y0)
        self._readback.box, self._readback.skip = box, False
        try:
            color, _ = r.render(self.scene, flags)
        finally:
            gl.glDisable(gl.GL_SCISSOR_TEST)
        return color

    def _figure_box(
        self, t: int, camera_pose: np.ndarray, shadow: bool = False, trails: bool = True
    ) -> tuple[int, int, int, int] | None:
        """Return the pixels (x0, y0, x1, y1), y down, that hold every figure (and trail) at frame ``t``.

        With a margin for the body's thickness; ``shadow``: and the figures' shadow on the floor. None when
        nothing is in front of the camera.
        """
        pts = [f.positions[min(max(t, 0), f.num_frames - 1)] for f in self.figures]
        if trails:
            pts += self._trails
        if shadow and self._shadow_window is not None:
            c = self._casters[min(max(t, 0), len(self._casters) - 1)]
            d = self._light.d
            ends = np.concatenate([c.a, c.b])
            pts.append(ends - (ends[:, 1:2] / d[1]) * d)  # where the light puts them on the floor
        p = (np.concatenate(pts) - camera_pose[:3, 3]) @ camera_pose[:3, :3]  # camera frame, looking down −z
        z = -p[:, 2]
        if not (z > 0.06).any():
            return None
        p, z = p[z > 0.06], z[z > 0.06]
        f = self.height / 2 / np.tan(self._yfov / 2)
        u = self.width / 2 + f * p[:, 0] / z
        v = self.height / 2 - f * p[:, 1] / z
        pad = 0.14 * f / z + 3  # thicker than the thickest body part (the head, 0.1 m), plus edge pixels
        x0, x1 = int(np.floor((u - pad).min())), int(np.ceil((u + pad).max()))
        y0, y1 = int(np.floor((v - pad).min())), int(np.ceil((v + pad).max()))
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.width), min(y1, self.height)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def close(self) -> None:
        """Release the offscreen renderer and its GL context (the stage renders no more frames afterwards)."""
        if self._renderer is not None:
            self._renderer._platform.make_current()
            self.floor.delete()
            self._figure_program.delete()
            self._renderer.delete()
            self._renderer = None

    def __enter__(self) -> Stage:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _concat_casters(parts: Sequence[Casters]) -> Casters:
    return Casters(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("a", "b", "r")))


class _Readback:
    """A read-back in place of pyrender's: colour only, resolving only the ``box`` that was multisampled.

    pyrender's also reads depth (and converts it to metres in NumPy) and always resolves the whole multisampled
    buffer. ``box`` None: nothing was multisampled, the single-sample buffer is read as it is.
    """

    def __init__(self, renderer) -> None:
        self.renderer = renderer
        self.box: tuple[int, int, int, int] | None = None
        self.skip = False  # the first of two passes: the second reads the frame
        self.crop = False  # read the box alone, (y1 − y0, x1 − x0, 3), not the whole frame
        renderer._read_main_framebuffer = self.read

    def read(self, scene, flags):
        import OpenGL.GL as gl

        r = self.renderer
        w, h = r._main_fb_dims
        if self.box is not None:
            x0, y0, x1, y1 = self.box
            gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, r._main_fb_ms)
            gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, r._main_fb)
            gl.glBlitFramebuffer(
                x0, h - y1, x1, h - y0, x0, h - y1, x1, h - y0, gl.GL_COLOR_BUFFER_BIT, gl.GL_NEAREST
            )
        elif self.skip:
            return None, None
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, r._main_fb)
        x, y, rw, rh = 0, 0, w, h
        if self.crop and self.box is not None:
            x0, y0, x1, y1 = self.box
            x, y, rw, rh = x0, h - y1, x1 - x0, y1 - y0
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)  # rows of any width, no padding
        buf = gl.glReadPixels(x, y, rw, rh, gl.GL_RGB, gl.GL_UNSIGNED_BYTE)
        img = np.flip(np.frombuffer(buf, np.uint8).reshape(rh, rw, 3), axis=0)
        return (img if self.crop else np.ascontiguousarray(img)), None


def _look_dir(direction: np.ndarray) -> np.ndarray:
    """Return a pose whose −Z axis points along ``direction`` (for directional lights)."""
    z = -direction / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, y, z
    return m
