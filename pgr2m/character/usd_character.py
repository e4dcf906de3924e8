"""Reading a UsdSkel character (``.usda`` / ``.usdc`` / ``.usd`` / ``.usdz``) with usd-core.

* **Joints**: the first ``Skeleton`` prim's ``joints`` (paths such as ``Hips/Spine/Chest``): the last path element
  is the joint's name, the path's parent its parent joint (UsdSkel's own topology).
* **Rest pose**: ``restTransforms`` (joint-local) composed down the hierarchy; without them the world
  ``bindTransforms`` are the rest pose (their locals are ``bind_parent⁻¹ · bind_child``). Never an animation's
  first frame. The Skeleton prim's own transform (and its ancestors') is applied.
* **Units and axes**: the stage's ``metersPerUnit`` and ``upAxis`` are converted here to pgr2m's metres, Y up
  (Z up: (x, y, z) → (x, z, −y)), the only place this module's numbers change frame.
* **Mesh** (where the file has one): every Mesh bound to that skeleton (UsdSkelBindingAPI) — its points through
  ``geomBindTransform``, ``faceVertexIndices`` fan-triangulated, ``jointIndices``/``jointWeights`` mapped to the
  skeleton's joint order (a mesh's own ``skel:joints`` order honoured, rigid binding expanded), the four largest
  influences kept per vertex and renormalised — merged into one :class:`pgr2m.exporters.mannequin.Mesh` in the
  rest pose (a bind pose that differs from the rest pose is skinned onto it), so USD output carries it.

Shapes: J joints, V vertices; USD matrices are row-vector (translation in the last row).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pgr2m.errors import InputError, require
from pgr2m.exporters.mannequin import Mesh

__all__ = ["read_usd_character", "USD_SUFFIXES"]

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
MAX_INFLUENCES = 4


def _singular_bind(path, skel_prim) -> InputError:
    return InputError(f"{path}: Skeleton {skel_prim.GetPath()} has a singular bindTransform (expected invertible "
                      "joint matrices)")


def _np(matrices) -> np.ndarray:
    """Convert a Vt.Matrix4dArray to (N, 4, 4) column-vector matrices (pgr2m's convention)."""
    return np.array([np.array(m) for m in matrices], dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)


def _to_pgr2m(up: str, meters: float) -> np.ndarray:
    """(4, 4) from the stage's frame to metres, Y up."""
    m = np.eye(4) * meters
    m[3, 3] = 1.0
    if up == "Z":
        m[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]) * meters
    return m


def _mesh(skel_prim, joint_order: list[str], bind: np.ndarray, rest: np.ndarray, to_world: np.ndarray,
          path: Path) -> Mesh | None:
    """Every mesh skinned to the skeleton, merged, in the rest pose (metres, Y up); None when there is none."""
    from pxr import Usd, UsdGeom, UsdSkel

    root_prim = skel_prim.GetParent()
    while root_prim and not root_prim.IsA(UsdSkel.Root):
        root_prim = root_prim.GetParent()
    if not root_prim:
        return None
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(root_prim)
    cache.Populate(root, Usd.TraverseInstanceProxies())
    try:
        skin_to_rest = rest @ np.linalg.inv(bind)  # (J, 4, 4) skeleton space: bind pose → rest pose
    except np.linalg.LinAlgError:
        raise _singular_bind(path, skel_prim) from None
    verts, faces, idx, wts = [], [], [], []
    count = 0
    for binding in cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies()):
        if binding.GetSkeleton().GetPrim() != skel_prim:
            continue
        for sq in binding.GetSkinningTargets():
            prim = sq.GetPrim()
            if not prim.IsA(UsdGeom.Mesh):
                continue
            mesh = UsdGeom.Mesh(prim)
            pts = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
            counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int64)
            fvi = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int64)
            if len(pts) == 0 or len(counts) == 0:
                continue
            got = sq.ComputeJointInfluences()
            if not got:
                continue
            ji, jw = (np.asarray(a) for a in got)
            n = sq.GetNumInfluencesPerComponent()
            own = sq.GetJointOrder()  # the mesh's skel:joints, when it has its own order
            if own:
                missing = [str(t) for t in own if str(t) not in joint_order]
                if missing:
                    raise InputError(f"{path}: mesh {prim.GetPath()} names joints the skeleton lacks: {missing[:5]}")
                ji = np.array([joint_order.index(str(t)) for t in own], dtype=np.int64)[ji]
            ji, jw = ji.reshape(-1, n), jw.reshape(-1, n).astype(np.float64)
            if sq.IsRigidlyDeformed():
                ji, jw = np.repeat(ji, len(pts), 0), np.repeat(jw, len(pts), 0)
            keep = np.argsort(-jw, axis=1, kind="stable")[:, :MAX_INFLUENCES]
            ji, jw = np.take_along_axis(ji, keep, 1), np.take_along_axis(jw, keep, 1)
            if ji.shape[1] < MAX_INFLUENCES:
                pad = MAX_INFLUENCES - ji.shape[1]
                ji, jw = np.pad(ji, ((0, 0), (0, pad))), np.pad(jw, ((0, 0), (0, pad)))
            total = jw.sum(1, keepdims=True)
            if (total <= 0).any():
                raise InputError(f"{path}: mesh {prim.GetPath()} has vertices with no joint weight")
            jw = jw / total
            geom = _np([sq.GetGeomBindTransform()])[0]
            p = (np.c_[pts, np.ones(len(pts))] @ geom.T)  # skeleton space, bind pose
            # linear-blend skinning from the bind pose onto the rest pose (the identity when they agree)
            p = np.einsum("vk,vkab,vb->va", jw, skin_to_rest[ji], p)
            verts.append((p @ to_world.T)[:, :3])
            tri = []
            start = 0
            for c in counts:
                tri += [(fvi[start], fvi[start + k], fvi[start + k + 1]) for k in range(1, c - 1)]
                start += c
            faces.append(np.asarray(tri, dtype=np.int64).reshape(-1, 3) + count)
            idx.append(ji.astype(np.int32))
            wts.append(jw.astype(np.float32))
            count += len(pts)
    if not verts:
        return None
    v = np.concatenate(verts).astype(np.float32)
    f = np.concatenate(faces).astype(np.int32)
    normals = np.zeros_like(v, dtype=np.float64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).astype(np.float64)
    for k in range(3):
        np.add.at(normals, f[:, k], fn)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return Mesh(v, f, np.concatenate(idx), np.concatenate(wts), normals.astype(np.float32))


def read_usd_character(path: Path):
    """Read the Character (metres, Y up, parents first) of the first UsdSkel Skeleton in ``path``."""
    require("pxr", "usd", "Reading a USD character")
    import torch
    from pxr import Tf, Usd, UsdGeom, UsdSkel

    from pgr2m.character.skeleton import Character
    from pgr2m.geometry.rotations import matrix_to_quat

    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        why = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else "unreadable"
        raise InputError(f"{path}: usd-core could not open this file as a USD stage ({why})") from exc
    if stage is None:
        raise InputError(f"{path}: usd-core could not open this file as a USD stage")
    skel_prim = next((p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)), None)
    if skel_prim is None:
        raise InputError(f"{path}: no UsdSkel Skeleton prim in this USD file, so no skeleton to retarget onto "
                         f"(expected a rigged character: a SkelRoot with a Skeleton)")
    skel = UsdSkel.Skeleton(skel_prim)
    tokens = [str(t) for t in (skel.GetJointsAttr().Get() or [])]
    if len(tokens) < 2:
        raise InputError(f"{path}: Skeleton {skel_prim.GetPath()} has {len(tokens)} joints; a character needs several")
    topo = UsdSkel.Topology(skel.GetJointsAttr().Get())
    ok, why = topo.Validate()
    if not ok:
        raise InputError(f"{path}: Skeleton {skel_prim.GetPath()} joints are not a valid hierarchy ({why})")
    usd_parents = [int(p) for p in topo.GetParentIndices()]
    roots = [tokens[k] for k, q in enumerate(usd_parents) if q < 0]
    if len(roots) != 1:
        raise InputError(f"{path}: Skeleton {skel_prim.GetPath()} has {len(roots)} root joints ({', '.join(roots[:4])}"
                         f"{' …' if len(roots) > 4 else ''}); a character's joints hang from one root (each path "
                         "under its parent's)")
    j = len(tokens)
    bind_attr, rest_attr = skel.GetBindTransformsAttr().Get(), skel.GetRestTransformsAttr().Get()
    rest_local = _np(rest_attr) if rest_attr is not None and len(rest_attr) == j else None
    bind = _np(bind_attr) if bind_attr is not None and len(bind_attr) == j else None
    if rest_local is None and bind is None:
        raise InputError(f"{path}: Skeleton {skel_prim.GetPath()} has neither restTransforms nor bindTransforms "
                         f"for its {j} joints (expected one of them to give the rest pose)")
    if rest_local is None:  # the bind pose is the rest pose: its locals are parent⁻¹ · child
        try:
            rest_local = np.stack([bind[c] if p < 0 else np.linalg.solve(bind[p], bind[c])
                                   for c, p in enumerate(usd_parents)])
        except np.linalg.LinAlgError:
            raise _singular_bind(path, skel_prim) from None
    rest = np.zeros((j, 4, 4))
    for c, p in enumerate(usd_parents):  # UsdSkel orders parents before children
        rest[c] = rest_local[c] if p < 0 else rest[p] @ rest_local[c]
    if bind is None:
        bind = rest.copy()
    skel_world = _np([UsdGeom.Xformable(skel_prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())])[0]
    up = str(UsdGeom.GetStageUpAxis(stage)).upper()
    meters = float(UsdGeom.GetStageMetersPerUnit(stage))
    if up not in ("Y", "Z") or not (np.isfinite(meters) and meters > 0):
        raise InputError(f"{path}: the stage's upAxis {up!r} and metersPerUnit {meters:g}: expected Y or Z, and a "
                         "size > 0")
    if not (np.isfinite(rest).all() and np.isfinite(bind).all() and np.isfinite(skel_world).all()):
        raise InputError(f"{path}: Skeleton {skel_prim.GetPath()}'s rest, bind or prim transforms are not finite")
    to_y = _to_pgr2m(up, meters)
    world = to_y @ skel_world @ rest
    pos = world[:, :3, 3]
    lin = world[:, :3, :3]
    rot = lin / np.cbrt(np.maximum(np.abs(np.linalg.det(lin)), 1e-12))[:, None, None]
    quats = matrix_to_quat(torch.from_numpy(rot)).numpy()
    names = [t.rsplit("/", 1)[-1] for t in tokens]
    if len(set(names)) != len(names):
        names = [t.replace("/", "_") if names.count(n) > 1 else n for t, n in zip(tokens, names, strict=True)]
    mesh = _mesh(skel_prim, tokens, bind, rest, to_y @ skel_world, path)
    placement = to_y @ skel_world @ np.linalg.inv(to_y)       # the Skeleton prim's frame, in metres, Y up
    return Character(path.stem, tuple(names), tuple(usd_parents), pos, quats, "usd", meters, up,
                     has_mesh=mesh is not None, mesh=mesh, placement=placement)
