"""USD (UsdSkel) export with usd-core: ``.usda`` / ``.usdc`` / ``.usd`` / ``.usdz``.

Stage layout (``defaultPrim`` = ``/Character``)::

    /Character      SkelRoot, customData["pgr2m"] = provenance (text, seed, backend, model hash …)
      Skeleton      Skeleton: joints (paths, parents first), bindTransforms (world), restTransforms (local),
                    skel:animationSource → Animation
      Animation     SkelAnimation: translations, rotations AND scales, all authored at every time code
      Mannequin     Mesh, SkelBindingAPI: skel:skeleton → Skeleton, jointIndices/jointWeights (4 per vertex)
                    (``Mesh`` instead when a character's own mesh is given)

Stage metadata is explicit: ``upAxis``, ``metersPerUnit``, ``timeCodesPerSecond`` = ``framesPerSecond`` = the
rig's fps, ``startTimeCode`` 0 and ``endTimeCode`` T−1 (time code = output frame). Blender's USD importer
needs the translations, rotations and scales sampled at the same times, so all three are written per frame.

USD matrices are row-vector (translation in the last row): the transpose of pgr2m's column-vector matrices.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from pgr2m.errors import PGR2MError, require
from pgr2m.exporters.mannequin import Mesh
from pgr2m.exporters.presets import ExportOptions
from pgr2m.exporters.rig import Rig, mannequin_for, provenance
from pgr2m.geometry.rotations_np import quat_to_matrix

__all__ = ["usd_stage", "save_stage", "joint_paths", "ROOT_PATH"]

ROOT_PATH = "/Character"


def _pxr():
    require("pxr", "usd", "USD export")
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    return Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt


def joint_paths(names: tuple[str, ...], parents: tuple[int, ...]) -> list[str]:
    """UsdSkel joint paths ("pelvis", "pelvis/left_hip", …), parents first (the rig order already is)."""
    out: list[str] = []
    for j, p in enumerate(parents):
        out.append(names[j] if p < 0 else f"{out[p]}/{names[j]}")
    return out


def _matrices(vt_cls, translations: np.ndarray, rotations: np.ndarray | None = None):
    """(J, 3) translations (+ optional (J, 4) wxyz rotations) → a Vt.Matrix4dArray (row-vector convention)."""
    j = translations.shape[0]
    m = np.tile(np.eye(4), (j, 1, 1))
    if rotations is not None:
        m[:, :3, :3] = quat_to_matrix(rotations).transpose(0, 2, 1)
    m[:, 3, :3] = translations
    return vt_cls.FromNumpy(np.ascontiguousarray(m))


def usd_stage(rig: Rig, options: ExportOptions, mesh: Mesh | None = None):
    """Build an in-memory ``Usd.Stage`` for ``rig`` (see the module docstring for the layout).

    ``mesh`` (rest pose, output units and axes, joint indices in rig order) replaces the mannequin: a
    character's own skinned mesh (written as the ``Mannequin`` prim's geometry, under the name ``Mesh``)."""
    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if rig.up_axis == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, rig.meters_per_unit)
    stage.SetTimeCodesPerSecond(rig.fps)
    stage.SetFramesPerSecond(rig.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(rig.num_frames - 1)
    info = provenance(rig)
    stage.GetRootLayer().customLayerData = {"pgr2m": info}

    root = UsdSkel.Root.Define(stage, ROOT_PATH)
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomDataByKey("pgr2m", info)
    UsdGeom.ModelAPI.Apply(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("component")

    paths = Vt.TokenArray(joint_paths(rig.joint_names, rig.parents))
    skel = UsdSkel.Skeleton.Define(stage, f"{ROOT_PATH}/Skeleton")
    skel.CreateJointsAttr(paths)
    skel.CreateJointNamesAttr(Vt.TokenArray(list(rig.joint_names)))
    rest_world = None if rig.rest_rotations is None else rig.rest_rotations.astype(np.float64)
    rest_local = None if rig.rest_rotations is None else rig.rest_local_rotations()
    skel.CreateBindTransformsAttr(_matrices(Vt.Matrix4dArray, rig.rest_world_positions(), rest_world))
    skel.CreateRestTransformsAttr(_matrices(Vt.Matrix4dArray, rig.offsets, rest_local))

    anim = UsdSkel.Animation.Define(stage, f"{ROOT_PATH}/Animation")
    anim.CreateJointsAttr(paths)
    tr_attr = anim.CreateTranslationsAttr()
    rot_attr = anim.CreateRotationsAttr()
    sc_attr = anim.CreateScalesAttr()
    trans = rig.translations.astype(np.float32)
    # (T, J, 4) wxyz → GfQuatf layout: Vt.QuatfArray.FromNumpy takes (imaginary xyz, real w)
    quat = np.ascontiguousarray(rig.rotations[..., [1, 2, 3, 0]].astype(np.float32))
    ones = np.ones((rig.num_joints, 3), dtype=np.float16)
    scales = Vt.Vec3hArray.FromNumpy(ones)
    for t in range(rig.num_frames):
        code = Usd.TimeCode(float(t))
        tr_attr.Set(Vt.Vec3fArray.FromNumpy(trans[t]), code)
        rot_attr.Set(Vt.QuatfArray.FromNumpy(quat[t]), code)
        sc_attr.Set(scales, code)
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    if options.mannequin or mesh is not None:
        mesh_data = mesh if mesh is not None else mannequin_for(rig, options.segments)
        prim_name = "Mannequin" if mesh is None else "Mesh"
        mesh = UsdGeom.Mesh.Define(stage, f"{ROOT_PATH}/{prim_name}")
        pts = mesh_data.vertices.astype(np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
        mesh.CreateFaceVertexCountsAttr(
            Vt.IntArray.FromNumpy(np.full(len(mesh_data.faces), 3, dtype=np.int32))
        )
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh_data.faces.reshape(-1).astype(np.int32)))
        mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(mesh_data.normals))
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreateDoubleSidedAttr(False)
        # the extent must hold every pose: the rest box grown by the farthest any joint travels
        travel = np.abs(rig.world_positions() - rig.rest_world_positions()[None]).reshape(-1, 3).max(axis=0)
        lo, hi = pts.min(axis=0) - travel, pts.max(axis=0) + travel
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
        mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(
            Vt.Vec3fArray([Gf.Vec3f(0.72, 0.72, 0.75)])
        )
        mb = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        mb.CreateSkeletonRel().SetTargets([skel.GetPath()])
        mb.CreateJointIndicesPrimvar(False, 4).Set(
            Vt.IntArray.FromNumpy(mesh_data.joint_indices.reshape(-1).astype(np.int32))
        )
        mb.CreateJointWeightsPrimvar(False, 4).Set(
            Vt.FloatArray.FromNumpy(mesh_data.joint_weights.reshape(-1).astype(np.float32))
        )
        mb.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    return stage


def save_stage(stage, path: str | os.PathLike, usdz: bool = False) -> Path:
    """Write ``stage`` to ``path`` in the format of its extension: .usda text, .usdc/.usd crate.

    ``usdz`` packages a crate file into a .usdz archive at ``path``. Callers make it atomic
    (``pgr2m.files.atomic_path``). A full disk is an ``OSError(ENOSPC)`` naming ``path``: usd-core's own
    exception, passed on, was reported as a bug, and a .usdz packaged onto a full disk as a damaged zip."""
    _, Sdf, _, _, _, _ = _pxr()
    path = Path(path)
    if not usdz:
        fmt = "usda" if path.suffix.lower() == ".usda" else "usdc"
        _written(path, lambda: stage.GetRootLayer().Export(str(path), args={"format": fmt}))
        return path
    from pxr import UsdUtils

    with tempfile.TemporaryDirectory(prefix="pgr2m-usdz-") as tmp:
        inner = Path(tmp) / "character.usdc"
        _written(path, lambda: stage.GetRootLayer().Export(str(inner), args={"format": "usdc"}))
        _written(path, lambda: UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(path)))
        if not zipfile.is_zipfile(path):
            if shutil.disk_usage(path.parent).free < inner.stat().st_size:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
            raise PGR2MError(f"USD wrote a damaged package {path}: not a zip archive")
    _zero_zip_times(path)
    return path


def _written(path: Path, write) -> None:
    """Run usd-core's ``write()``; its failure as an OSError (a full disk) or a PGR2MError naming ``path``."""
    try:
        ok = write()
    except Exception as exc:    # noqa: BLE001 - pxr's Tf.ErrorException: its message says what went wrong
        if "No space left on device" in str(exc):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise PGR2MError(f"USD could not write {path}: {' '.join(str(exc).split())[:300]}") from None
    if not ok:
        raise PGR2MError(f"USD could not write {path}")


def _zero_zip_times(path: Path) -> None:
    """Set every entry's DOS time stamp in the .usdz (a zip) to 1980-01-01 00:00, in place.

    The same stage then gives the same bytes; offsets and the 64-byte alignment are untouched."""
    import struct
    import zipfile

    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        locals_, start = [i.header_offset for i in z.infolist()], z.start_dir
    for off in locals_:  # local header: signature, version, flags, method, time (+10), date (+12)
        struct.pack_into("<HH", data, off + 10, 0, 0x21)
    off = start
    while data[off:off + 4] == b"PK\x01\x02":  # central directory: time (+12), date (+14)
        struct.pack_into("<HH", data, off + 12, 0, 0x21)
        n, m, k = struct.unpack_from("<HHH", data, off + 28)
        off += 46 + n + m + k
    path.write_bytes(bytes(data))
