"""The mannequin: a procedural, licence-free body mesh, skinned.

Every exporter needs a body so that viewers show more than bones; the renderer may reuse it too. The mesh is
built in the rest pose from joint positions (J, 3) and a parent array (and, optionally, joint names and the
joints that only translate), nothing else:

* each bone parent→child gets a capsule whose vertices follow the parent joint (the joint whose rotation moves
  that bone), blending towards the child joint near the child end so that elbows and knees bend smoothly;
* the **torso has volume**: the bones of the spine (root → chest, the joint where the arms branch off) are thick,
  and a capsule across the hips (between the pelvis' two side children) and one across the shoulders (between
  the chest's side children) give it width;
* a **nose** on the head shows which way the figure faces (the way its feet point in the rest pose);
* **soles on the floor**: the capsules of the bones at the lowest joints (the feet) are cut flat at the height
  of those joints (the exporters then shape each sole to the floor where the motion's foot stands:
  :mod:`pgr2m.exporters.soles`);
* bones to joints that only translate (a mocap root left at the origin while the hips travel) get no capsule.

Deterministic: same inputs → same arrays.

Shapes: V vertices, J joints, ``n_faces`` triangles; ``joint_indices``/``joint_weights`` are (V, 4) (glTF's
JOINTS_0/WEIGHTS_0 layout; unused slots have joint 0 and weight 0), weights sum to 1 per vertex.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.rotations_np import quat_to_matrix

__all__ = [
    "MannequinConfig",
    "Mesh",
    "mannequin_mesh",
    "capsule",
    "skin",
    "T2M_BONE_RADIUS_M",
    "HEAD_RADIUS_M",
    "HEAD_LIFT",
    "NOSE",
    "CROSS_BARS",
]

INFLUENCES = 4

# The body, shared with the renderer's instanced figure (render/figure.py) so that a preview looks like what a user
# imports. Capsule radius (m) per child joint of a T2M bone (other skeletons: a length-based radius); the spine's
# make the torso.
T2M_BONE_RADIUS_M: dict[str, float] = {
    "left_hip": 0.075, "right_hip": 0.075, "spine1": 0.105, "left_knee": 0.07, "right_knee": 0.07,
    "spine2": 0.11, "left_ankle": 0.05, "right_ankle": 0.05, "spine3": 0.115, "left_foot": 0.04,
    "right_foot": 0.04, "neck": 0.05, "left_collar": 0.06, "right_collar": 0.06, "head": 0.045,
    "left_shoulder": 0.05, "right_shoulder": 0.05, "left_elbow": 0.042, "right_elbow": 0.042,
    "left_wrist": 0.036, "right_wrist": 0.036,
}  # fmt: skip
HEAD_RADIUS_M = 0.1
HEAD_LIFT = 0.5  # the head sphere's centre: this many head radii above the head joint, along neck → head
# the nose: from NOSE[0] to NOSE[1] head radii in front of the head's centre, NOSE[2] head radii thick
NOSE = (0.55, 1.0, 0.22)
# T2M capsules across the body (joint a, joint b, radius m): the hips and the shoulders give the torso width
CROSS_BARS: tuple[tuple[str, str, float], ...] = (
    ("left_hip", "right_hip", 0.09), ("left_collar", "right_collar", 0.07),
)  # fmt: skip


@dataclass(frozen=True)
class MannequinConfig:
    """Look of the mannequin. Radii are metres; a bone's radius is ``radius_ratio`` × its length, clamped."""

    segments: int = 12  # vertices around each capsule (tessellation); 12 → ~4k triangles for 22 joints
    radius_ratio: float = 0.2
    min_radius_m: float = 0.025
    max_radius_m: float = 0.065
    head_radius_m: float = HEAD_RADIUS_M  # a sphere on a joint named "…head…" (none when no such joint)
    spine_radius_m: float = 0.095  # the spine bones (root → chest)
    hips_radius_m: float = 0.09  # the capsule across the hips
    shoulders_radius_m: float = 0.07  # the capsule across the shoulders
    nose_radius_ratio: float = NOSE[2]  # of the head radius
    floor_band_m: float = 0.03  # joints this close to the lowest rest joint are on the floor
    blend_start: float = (
        0.75  # along a bone (0 parent … 1 child) where the child joint's weight starts rising
    )
    blend_max: float = 0.5  # the child joint's weight at the child end


class Mesh(NamedTuple):
    """A triangle mesh with linear-blend-skinning weights, in the rest pose."""

    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (n_faces, 3) int32, counter-clockwise seen from outside
    joint_indices: np.ndarray  # (V, 4) int32
    joint_weights: np.ndarray  # (V, 4) float32, rows sum to 1
    normals: np.ndarray  # (V, 3) float32, unit


def capsule(
    start: np.ndarray, end: np.ndarray, radius: float, segments: int = 12
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mesh a closed capsule around the segment start→end: vertices (V, 3), faces, normals (V, 3), t (V,).

    ``t`` is each vertex's position along the segment, 0 at ``start`` and 1 at ``end`` (caps clamp to 0/1).
    A zero-length segment gives a sphere.
    """
    segments = max(int(segments), 3)
    rings = max(segments // 4, 2)  # latitude rings per hemisphere
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    axis = end - start
    length = float(np.linalg.norm(axis))
    basis = _basis_along(axis / length if length > 1e-9 else np.array([0.0, 1.0, 0.0]))
    # latitude angles from the start pole (-π/2) to the end pole (+π/2); the equator ring is doubled, one per
    # half
    if length > 1e-9:
        lat = np.concatenate(
            (np.linspace(-np.pi / 2, 0.0, rings + 1)[1:], np.linspace(0.0, np.pi / 2, rings + 1)[:-1])
        )
    else:  # a sphere: one equator ring, no zero-height band
        lat = np.linspace(-np.pi / 2, np.pi / 2, 2 * rings + 1)[1:-1]
    lon = np.arange(segments) * (2 * np.pi / segments)
    cl, sl = np.cos(lat)[:, None], np.sin(lat)[:, None]
    # unit normals in the local frame (x, y along the bone, z): ring r, segment s
    n_local = np.stack(
        (cl * np.cos(lon)[None], np.broadcast_to(sl, (lat.size, segments)), cl * np.sin(lon)[None]), -1
    ).reshape(-1, 3)
    along = np.repeat(np.where((np.arange(lat.size) < rings) | (length <= 1e-9), 0.0, length), segments)
    n_local = np.concatenate(([[0.0, -1.0, 0.0]], n_local, [[0.0, 1.0, 0.0]]))
    along = np.concatenate(([0.0], along, [length]))
    centre_local = np.zeros_like(n_local)
    centre_local[:, 1] = along
    normals = n_local @ basis.T
    verts = start + centre_local @ basis.T + radius * normals
    t = along / length if length > 1e-9 else np.zeros_like(along)
    faces = _capsule_faces(lat.size, segments)
    return verts, faces, normals, t


def _basis_along(y: np.ndarray) -> np.ndarray:
    """Return a right-handed orthonormal basis (3, 3) whose columns are (x, y, z) with column 1 = ``y``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    z = np.cross(helper, y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack((x, y, z), axis=1)


def _capsule_faces(n_rings: int, segments: int) -> np.ndarray:
    """Triangles of a capsule: a bottom pole (vertex 0), ``n_rings`` rings and a top pole (last vertex)."""
    s = np.arange(segments)
    s1 = (s + 1) % segments
    ring = lambda r: 1 + r * segments  # noqa: E731 — index of the first vertex of ring r
    top = 1 + n_rings * segments
    # winding: longitude increases from +x towards +z, i.e. clockwise seen from +y; outward faces need (a, c,
    # b)
    tris = [np.stack((np.zeros(segments, dtype=np.int64), ring(0) + s, ring(0) + s1), -1)]
    for r in range(n_rings - 1):
        a, b = ring(r) + s, ring(r) + s1
        c, d = ring(r + 1) + s, ring(r + 1) + s1
        tris.append(np.stack((a, c, b), -1))
        tris.append(np.stack((b, c, d), -1))
    tris.append(np.stack((ring(n_rings - 1) + s, np.full(segments, top), ring(n_rings - 1) + s1), -1))
    return np.concatenate(tris)


def _trunk(parents: Sequence[int], head: int | None, skip: set[int]) -> tuple[list[int], int | None]:
    """Find the joints from the root to the chest along the path to the head, and the chest.

    The chest is the last joint on that path with two or more children; without a head joint there are none.
    """
    if head is None:
        return [], None
    path = [head]
    while parents[path[-1]] >= 0:
        path.append(parents[path[-1]])
    path = path[::-1]  # root … head
    kids = [sum(1 for q in parents if q == k) for k in range(len(parents))]
    branching = [k for k in path[:-1] if kids[k] >= 2 and k not in skip]
    if not branching:
        return [], None
    chest = branching[-1]
    return [k for k in path[: path.index(chest) + 1] if k not in skip], chest


def _side_children(parents: Sequence[int], joint: int, path: set[int], skip: set[int]) -> list[int]:
    return [k for k, q in enumerate(parents) if q == joint and k not in path and k not in skip]


def mannequin_mesh(
    rest_positions: np.ndarray,
    parents: Sequence[int],
    segments: int = 12,
    joint_names: Sequence[str] | None = None,
    config: MannequinConfig | None = None,
    translating: Sequence[int] = (),
) -> Mesh:
    """Mesh the skinned mannequin for a skeleton in its rest pose.

    ``rest_positions`` (J, 3) are world joint positions of the rest pose (any unit: radii are scaled by the
    median bone length relative to a 0.14 m human bone when the skeleton is not in metres, see below), Y up,
    ``parents`` (J,) with -1 for the root. ``segments`` sets the tessellation (≥ 3). ``joint_names``
    (optional) finds the head joint (torso, nose). ``translating``: joints whose bone from their parent is not a
    bone (no capsule).
    """
    cfg = config or MannequinConfig(segments=segments)
    seg = segments if config is None else cfg.segments
    rest = np.asarray(rest_positions, dtype=np.float64)
    j = rest.shape[0]
    if rest.shape != (j, 3) or len(parents) != j:
        raise ValueError(
            f"mannequin_mesh needs rest_positions (J, 3) and J parents; got {rest.shape}, {len(parents)}"
        )
    skip = set(int(k) for k in translating)
    lengths = np.array([np.linalg.norm(rest[i] - rest[p]) if p >= 0 else 0.0 for i, p in enumerate(parents)])
    bones = [i for i, p in enumerate(parents) if p >= 0 and lengths[i] > 1e-9 and i not in skip]
    # unit scale: a human skeleton in metres has a median bone of ~0.14 m; centimetres give ~14
    unit = max(float(np.median(lengths[bones])) / 0.14, 1e-9) if bones else 1.0
    unit = 1.0 if 0.2 < unit < 5.0 else unit
    heads = [i for i, name in enumerate(joint_names or ()) if "head" in name.lower()]
    head = heads[0] if heads and cfg.head_radius_m > 0 else None
    trunk, chest = _trunk(parents, head, skip)
    drawn = sorted(set(bones) | {parents[i] for i in bones})
    floor = rest[drawn, 1].min() if drawn else 0.0  # the lowest joint of the body (not a root left on the floor)
    has_child = {q for q in parents if q >= 0}
    on_floor = {k for k in range(j) if rest[k, 1] - floor < cfg.floor_band_m * unit}
    verts, faces, normals, idx, wts = [], [], [], [], []
    offset = 0

    def add(v: np.ndarray, f: np.ndarray, n: np.ndarray, ji: np.ndarray, jw: np.ndarray) -> None:
        nonlocal offset
        verts.append(v)
        faces.append(f + offset)
        normals.append(n)
        idx.append(ji)
        wts.append(jw)
        offset += v.shape[0]

    def rigid(a: np.ndarray, b: np.ndarray, radius: float, joint: int) -> None:
        v, f, n, _ = capsule(a, b, radius, seg)
        ji = np.zeros((v.shape[0], INFLUENCES), dtype=np.int32)
        jw = np.zeros((v.shape[0], INFLUENCES), dtype=np.float64)
        ji[:, 0], jw[:, 0] = joint, 1.0
        add(v, f, n, ji, jw)

    for i in bones:
        p = parents[i]
        r = float(np.clip(cfg.radius_ratio * lengths[i], cfg.min_radius_m * unit, cfg.max_radius_m * unit))
        name = joint_names[i] if joint_names is not None else ""
        if name in T2M_BONE_RADIUS_M:
            r = T2M_BONE_RADIUS_M[name] * unit
        elif p in trunk and i in trunk + [c for c in range(j) if parents[c] == chest and c not in has_child]:
            r = cfg.spine_radius_m * unit
        v, f, n, t = capsule(rest[p], rest[i], r, seg)
        if i in on_floor or p in on_floor:  # a foot: a flat sole where its joints touch the floor
            under = v[:, 1] < floor
            v[under, 1] = floor
            n[under] = [0.0, -1.0, 0.0]
        # the child's weight rises smoothly from blend_start to the child end
        u = np.clip((t - cfg.blend_start) / max(1.0 - cfg.blend_start, 1e-9), 0.0, 1.0)
        bw = cfg.blend_max * u * u * (3 - 2 * u)
        ji = np.zeros((v.shape[0], INFLUENCES), dtype=np.int32)
        jw = np.zeros((v.shape[0], INFLUENCES), dtype=np.float64)
        ji[:, 0], jw[:, 0] = p, 1.0 - bw
        ji[:, 1], jw[:, 1] = i, bw
        ji[bw == 0, 1] = 0  # unused slot: joint 0, weight 0
        add(v, f, n, ji, jw)
    if trunk:
        path = set(trunk)
        pelvis = next((k for k in trunk if len(_side_children(parents, k, path, skip)) >= 2), None)
        for joint, radius in ((pelvis, cfg.hips_radius_m), (chest, cfg.shoulders_radius_m)):
            side = _side_children(parents, joint, path, skip) if joint is not None else []
            if len(side) >= 2:
                a, b = rest[side[0]], rest[side[1]]
                inset = (b - a) * 0.12  # the capsule's ends stay inside the limbs' first joints
                rigid(a + inset, b - inset, radius * unit, joint)
    if head is not None:
        r = cfg.head_radius_m * unit
        up = rest[head] - rest[parents[head]] if parents[head] >= 0 else np.array([0.0, 1.0, 0.0])
        up = up / max(np.linalg.norm(up), 1e-12)
        centre = rest[head] + up * HEAD_LIFT * r
        rigid(centre, centre, r, head)
        # the way the figure faces: where its feet point (rest pose), else +Z (the canonical facing)
        toes = [k for k in on_floor if parents[k] >= 0 and k not in has_child]
        fwd = sum((rest[k] - rest[parents[k]] for k in toes), np.zeros(3))
        fwd[1] = 0.0
        fwd = fwd / np.linalg.norm(fwd) if np.linalg.norm(fwd) > 1e-9 else np.array([0.0, 0.0, 1.0])
        nose = cfg.nose_radius_ratio * r
        rigid(centre + fwd * (NOSE[0] * r), centre + fwd * (NOSE[1] * r), nose, head)
    if not verts:
        raise InputError("the skeleton has no bone of non-zero length, so no mannequin to skin: export it as .bvh, "
                         "or without a mesh (--no-mannequin)")
    jw = np.concatenate(wts)
    jw /= jw.sum(axis=1, keepdims=True)
    return Mesh(
        vertices=np.concatenate(verts).astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        joint_indices=np.concatenate(idx).astype(np.int32),
        joint_weights=jw.astype(np.float32),
        normals=np.concatenate(normals).astype(np.float32),
    )


def skin(
    mesh: Mesh, rest_positions: np.ndarray, world_positions: np.ndarray, world_rotations: np.ndarray
) -> np.ndarray:
    """Linear blend skinning: the mesh's vertices (T, V, 3) posed by joint world transforms.

    ``rest_positions`` (J, 3) is the rest pose the mesh was built in (its joint rotations are the identity);
    ``world_positions`` (T, J, 3) and ``world_rotations`` (T, J, 4) (w, x, y, z) are each frame's joint world
    transforms, e.g. from ``pgr2m.exporters.prepare(motion).world_transforms()``.
    """
    rest = np.asarray(rest_positions, dtype=np.float64)
    pos = np.asarray(world_positions, dtype=np.float64)
    q = np.asarray(world_rotations, dtype=np.float64)
    rot = quat_to_matrix(q)  # (T, J, 3, 3), normalised first
    v = mesh.vertices.astype(np.float64)
    out = np.zeros((pos.shape[0],) + v.shape)
    for slot in range(mesh.joint_indices.shape[1]):
        j = mesh.joint_indices[:, slot]
        wt = mesh.joint_weights[:, slot].astype(np.float64)
        if not wt.any():
            continue
        local = v - rest[j]  # (V, 3)
        moved = np.einsum("tvab,vb->tva", rot[:, j], local) + pos[:, j]
        out += wt[None, :, None] * moved
    return out.astype(np.float32)
