"""USD (UsdSkel) characters: read with their rest pose, units and up axis, retargeted, checked through usd-core.

Two characters: one written by pgr2m's own USD exporter (a retargeted procedural Unreal-named A-pose character,
whose restTransforms are the character's rest pose, not its first frame), and one authored here directly with
pxr in centimetres, Z up, with bindTransforms only (rotated joint frames, as DCC rigs have) and a skinned mesh.
The output is read back with usd-core's UsdSkel queries (joint world transforms, skinned points).
"""

from __future__ import annotations

import numpy as np
import pytest

from pgr2m.character import read_character, retarget_to_file
from pgr2m.character.procedural import _bone_frames, make_character, write_character
from pgr2m.data.procedural import walk
from pgr2m.errors import InputError
from pgr2m.exporters.mannequin import mannequin_mesh
from pgr2m.geometry.skeleton import T2M

pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

TOL_M = 0.02


@pytest.fixture(scope="module")
def motion():
    return walk(seconds=3.0, turn_deg=90.0)


def _z_up_cm(p: np.ndarray) -> np.ndarray:
    """pgr2m metres, Y up → centimetres, Z up."""
    return np.stack((p[..., 0], -p[..., 2], p[..., 1]), axis=-1) * 100.0


def _pxr_character(path, pc, with_mesh=True):
    """A UsdSkel character authored with pxr: cm, Z up, bindTransforms only (rotated joint frames), skinned mesh."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    root = UsdSkel.Root.Define(stage, "/Hero")
    stage.SetDefaultPrim(root.GetPrim())
    paths = []
    for j, p in enumerate(pc.parents):
        paths.append(pc.joint_names[j] if p < 0 else f"{paths[p]}/{pc.joint_names[j]}")
    skel = UsdSkel.Skeleton.Define(stage, "/Hero/Rig")
    skel.CreateJointsAttr(Vt.TokenArray(paths))
    frames = _bone_frames(pc)  # (J, 3, 3) Y up world rotations, local +Y along the bone
    conv = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # Y up → Z up
    world = np.tile(np.eye(4), (len(pc.parents), 1, 1))
    world[:, :3, :3] = conv @ frames
    world[:, :3, 3] = _z_up_cm(pc.rest_positions)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(world.transpose(0, 2, 1))))
    if with_mesh:
        mesh = mannequin_mesh(pc.rest_positions, pc.parents, segments=8, joint_names=pc.joint_names)
        m = UsdGeom.Mesh.Define(stage, "/Hero/Body")
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(_z_up_cm(mesh.vertices.astype(np.float64)).astype(np.float32)))
        m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.faces.reshape(-1).astype(np.int32)))
        b = UsdSkel.BindingAPI.Apply(m.GetPrim())
        b.CreateSkeletonRel().SetTargets([skel.GetPath()])
        b.CreateJointIndicesPrimvar(False, 4).Set(Vt.IntArray.FromNumpy(mesh.joint_indices.reshape(-1).astype(np.int32)))
        b.CreateJointWeightsPrimvar(False, 4).Set(
            Vt.FloatArray.FromNumpy(mesh.joint_weights.reshape(-1).astype(np.float32)))
        b.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    stage.GetRootLayer().Save()
    return path


def _usd_joints(path):
    """Per frame joint world positions (T, J, 3) in metres, Y up, from UsdSkel's own queries; and the stage."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    mpu, up = UsdGeom.GetStageMetersPerUnit(stage), UsdGeom.GetStageUpAxis(stage)
    out = []
    for k in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1):
        xf = query.ComputeJointWorldTransforms(UsdGeom.XformCache(k))
        p = np.array([np.array(m.ExtractTranslation()) for m in xf]) * mpu
        out.append(p if up == UsdGeom.Tokens.y else np.stack((p[:, 0], p[:, 2], -p[:, 1]), -1))
    return np.stack(out), stage, skel


def _check(res, motion, out):
    """Feet follow the motion's scaled by leg length within 2 cm; bones keep the character's lengths (file read);
    the root above the pelvis stays where it rests (the default root motion: the pelvis travels)."""
    pos, _, _ = _usd_joints(out)
    assert pos.shape[0] == motion.num_frames
    cm = res.joint_map.mapped()
    for side in ("left", "right"):
        got = pos[:, cm[f"{side}_ankle"]]
        want = res.scale * motion.positions[:, T2M.joint_names.index(f"{side}_ankle")].astype(np.float64)
        err = np.linalg.norm(got - want, axis=-1).max()
        assert err < TOL_M, f"{side} ankle off the scaled motion by {err * 100:.2f} cm"
    rest = res.character.rest_positions
    pelvis = cm["pelvis"]                  # it carries the travel: its link to a root above it is no bone
    for c, p in enumerate(res.character.parents):
        if p >= 0 and c != pelvis:
            posed = np.linalg.norm(pos[:, c] - pos[:, p], axis=-1)
            assert np.abs(posed - np.linalg.norm(rest[c] - rest[p])).max() < 1e-3
    for r in (j for j, p in enumerate(res.character.parents) if p < 0):
        assert np.abs(pos[:, r] - pos[:1, r]).max() < 1e-6
    return pos


def test_usd_character_written_by_pgr2m(tmp_path, motion):
    pc = make_character("unreal", pose="A", scale=1.12)
    first, _ = retarget_to_file(motion, write_character(pc, tmp_path / "ue.bvh"), tmp_path / "ue.usda",
                                target="unreal")  # cm, Z up, its rest pose in restTransforms
    ch = read_character(first)
    assert ch.kind == "usd" and ch.up_axis == "Z" and abs(ch.meters_per_unit - 0.01) < 1e-12
    assert sorted(ch.joint_names) == sorted(pc.joint_names)
    order = [pc.joint_names.index(n) for n in ch.joint_names]
    assert np.abs(ch.rest_positions - pc.rest_positions[order]).max() < 1e-5  # the rest pose, not frame 0
    assert ch.has_mesh and ch.mesh is not None  # the mannequin it carries
    out, res = retarget_to_file(motion, ch, tmp_path / "again.usdc", units="m", up_axis="Y")
    assert res.joint_map.profile == "unreal" and abs(res.scale - 1.12) < 0.01
    _check(res, motion, out)


def test_usd_character_authored_with_pxr_cm_z_up(tmp_path, motion):
    pc = make_character("unreal", pose="T", scale=0.9)
    src = _pxr_character(tmp_path / "hero.usda", pc)
    ch = read_character(src)
    assert ch.kind == "usd" and ch.up_axis == "Z" and ch.meters_per_unit == pytest.approx(0.01)
    assert np.abs(ch.rest_positions - pc.rest_positions).max() < 1e-5  # bindTransforms through cm, Z up
    want_mesh = mannequin_mesh(pc.rest_positions, pc.parents, segments=8, joint_names=pc.joint_names)
    assert ch.mesh is not None and np.abs(ch.mesh.vertices - want_mesh.vertices).max() < 1e-5
    out, res = retarget_to_file(motion, src, tmp_path / "hero_walk.usda", units="cm", up_axis="Z")
    pos = _check(res, motion, out)
    # the character's own mesh is in the output, skinned: UsdSkel's skinning moves it with its joints
    _, stage, skel = _usd_joints(out)
    mesh_prim = stage.GetPrimAtPath("/Character/Mesh")
    assert mesh_prim and not stage.GetPrimAtPath("/Character/Mannequin")
    assert len(UsdGeom.Mesh(mesh_prim).GetPointsAttr().Get()) == len(want_mesh.vertices)
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Character"))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    sq = cache.GetSkinningQuery(mesh_prim)
    query = cache.GetSkelQuery(skel)
    ji = want_mesh.joint_indices
    rigid = np.flatnonzero(want_mesh.joint_weights[:, 0] > 0.999)  # vertices bound to one joint only
    assert len(rigid) > 100
    for k in (0, motion.num_frames // 2, motion.num_frames - 1):
        xf = query.ComputeSkinningTransforms(Usd.TimeCode(k))
        pts = Vt.Vec3fArray(UsdGeom.Mesh(mesh_prim).GetPointsAttr().Get())
        assert sq.ComputeSkinnedPoints(xf, pts, k)
        p = _z_up_cm_inv(np.array(pts, dtype=np.float64))
        d_posed = np.linalg.norm(p[rigid] - pos[k, ji[rigid, 0]], axis=-1)
        d_rest = np.linalg.norm(want_mesh.vertices[rigid] - pc.rest_positions[ji[rigid, 0]], axis=-1)
        assert np.abs(d_posed - d_rest).max() < 1e-3  # rigidly carried by its joint
    mid = pos[:, res.joint_map.mapped()["pelvis"]]
    assert np.linalg.norm(mid[-1] - mid[0]) > 1.0  # the walk travels (and the mesh with it, checked above)


def _z_up_cm_inv(p: np.ndarray) -> np.ndarray:
    """Centimetres, Z up → metres, Y up."""
    return np.stack((p[..., 0], p[..., 2], -p[..., 1]), axis=-1) / 100.0


def test_usd_without_a_skeleton_is_a_clear_error(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "cube.usda"))
    UsdGeom.Cube.Define(stage, "/Cube")
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"cube\.usda: no UsdSkel Skeleton prim") as err:
        read_character(tmp_path / "cube.usda")
    assert "\n" not in str(err.value)
    (tmp_path / "junk.usda").write_text("not usd at all")
    with pytest.raises(InputError, match="could not open this file as a USD stage"):
        read_character(tmp_path / "junk.usda")


def test_usd_rest_differs_from_bind_and_a_mesh_with_its_own_joint_order(tmp_path):
    """restTransforms (an A-pose) win over bindTransforms (a T-pose); the mesh, bound in the T-pose and naming its
    joints in its own ``skel:joints`` order, is skinned onto the rest pose (as UsdSkel skins it) with the skeleton's
    joint indices."""
    t_pose, a_pose = make_character("unreal", pose="T"), make_character("unreal", pose="A")
    path = _pxr_character(tmp_path / "ab.usda", t_pose)
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hero/Rig"))
    local = np.tile(np.eye(4), (len(a_pose.parents), 1, 1))  # identity joint frames, A-pose offsets, cm Z up
    for c, p in enumerate(a_pose.parents):
        local[c, :3, 3] = _z_up_cm(a_pose.rest_positions[c] - (a_pose.rest_positions[p] if p >= 0 else 0.0))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(local.transpose(0, 2, 1))))
    mesh = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Hero/Body"))
    tokens = list(skel.GetJointsAttr().Get())
    mesh.CreateJointsAttr(Vt.TokenArray(tokens[::-1]))  # its own order: reversed
    ji = np.asarray(mesh.GetJointIndicesPrimvar().Get()).reshape(-1, 4)
    mesh.GetJointIndicesPrimvar().Set(Vt.IntArray.FromNumpy((len(tokens) - 1 - ji).reshape(-1).astype(np.int32)))
    stage.GetRootLayer().Save()
    ch = read_character(path)
    assert np.abs(ch.rest_positions - a_pose.rest_positions).max() < 1e-5  # the rest, not the bind pose
    want = mannequin_mesh(t_pose.rest_positions, t_pose.parents, segments=8, joint_names=t_pose.joint_names)
    assert np.array_equal(ch.mesh.joint_indices[want.joint_weights > 0], want.joint_indices[want.joint_weights > 0])
    # the same as UsdSkel's own skinning of the un-animated skeleton (its rest transforms)
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Hero")), Usd.TraverseInstanceProxies())
    body = stage.GetPrimAtPath("/Hero/Body")
    pts = Vt.Vec3fArray(UsdGeom.Mesh(body).GetPointsAttr().Get())
    xf = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Hero/Rig"))).ComputeSkinningTransforms(
        Usd.TimeCode.Default())
    assert cache.GetSkinningQuery(body).ComputeSkinnedPoints(xf, pts, Usd.TimeCode.Default())
    usd_rest = _z_up_cm_inv(np.array(pts, dtype=np.float64))
    assert np.abs(ch.mesh.vertices - usd_rest).max() < 1e-5
    assert np.abs(ch.mesh.vertices - want.vertices).max() > 0.05  # the rest pose is not the bind pose


def test_usdz_character_through_the_cli(tmp_path, motion, capsys):
    from pgr2m.cli import main

    pc = make_character("unreal", pose="T", scale=0.9)
    retarget_to_file(motion, _pxr_character(tmp_path / "hero.usda", pc), tmp_path / "hero.usdz", units="cm")
    motion.save(tmp_path / "walk.npz")
    assert main(["retarget", str(tmp_path / "walk.npz"), "--to", str(tmp_path / "hero.usdz"), "--out",
                 str(tmp_path / "out.usda"), "--units", "m"]) == 0
    assert "22 of 22 joints mapped (unreal)" in capsys.readouterr().out
    pos, stage, _ = _usd_joints(tmp_path / "out.usda")
    assert stage.GetPrimAtPath("/Character/Mesh")  # the character's own mesh, carried through .usdz
    assert pos.shape == (motion.num_frames, len(pc.parents), 3)
    assert main(["retarget", str(tmp_path / "walk.npz"), "--to", str(tmp_path / "none.usda"), "--out",
                 str(tmp_path / "x.usda")]) == 2
    assert "no such character file" in capsys.readouterr().err


def test_a_placed_usd_skeleton_starts_where_it_stands_and_walks_the_way_it_faces(tmp_path):
    """A Skeleton prim moved (2 m, 1 m) and turned a quarter about the stage's up axis (Z, centimetres): the
    retargeted walk starts at the character's pelvis and travels the way the character faces (its hips' normal),
    not from the world's origin along +Z."""
    pc = make_character("unreal", pose="T", scale=0.9)
    src = _pxr_character(tmp_path / "hero.usda", pc, with_mesh=False)
    stage = Usd.Stage.Open(str(src))
    rig = UsdGeom.Xformable(stage.GetPrimAtPath("/Hero/Rig"))
    rig.AddTranslateOp().Set(Gf.Vec3d(200.0, 100.0, 0.0))
    rig.AddRotateZOp().Set(90.0)
    stage.GetRootLayer().Save()
    ch = read_character(src)
    out, res = retarget_to_file(walk(seconds=3.0), src, tmp_path / "walk.usda", units="cm", up_axis="Z")
    pos, _, _ = _usd_joints(out)
    cm = res.joint_map.mapped()
    start = ch.rest_positions[cm["pelvis"]]
    np.testing.assert_allclose(start[[0, 2]], [2.0, -1.0], atol=1e-6)          # Z-up (200, 100) cm → Y-up metres
    pelvis = pos[:, cm["pelvis"]]
    assert np.linalg.norm((pelvis[0] - start)[[0, 2]]) < 0.02, pelvis[0]
    left = ch.rest_positions[cm["left_hip"]] - ch.rest_positions[cm["right_hip"]]
    faces = np.array([-left[2], 0.0, left[0]]) / np.hypot(left[0], left[2])   # left at +X faces +Z
    travel = (pelvis[-1] - pelvis[0]) * np.array([1.0, 0.0, 1.0])
    assert faces @ travel / np.linalg.norm(travel) > 0.99 and np.linalg.norm(travel) > 2.0, (faces, travel)


def test_a_damaged_usd_character_is_one_clear_error(tmp_path):
    """Non-finite rest transforms (legal in USD) went on into NaN outputs, a metersPerUnit of 0 into an internal
    error, a second root joint into one at the BVH writer (an audit): each is refused where it is read."""
    pc = make_character("unreal", pose="T", scale=0.9)
    bad = _pxr_character(tmp_path / "nan.usda", pc, with_mesh=False)
    stage = Usd.Stage.Open(str(bad))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hero/Rig"))
    m = np.array(skel.GetBindTransformsAttr().Get())
    m[3, 3, 0] = np.nan
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(m))
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match="not finite"):
        read_character(bad)
    scale = _pxr_character(tmp_path / "mpu.usda", pc, with_mesh=False)
    stage = Usd.Stage.Open(str(scale))
    UsdGeom.SetStageMetersPerUnit(stage, 0.0)
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match="metersPerUnit"):
        read_character(scale)
    roots = _pxr_character(tmp_path / "roots.usda", pc, with_mesh=False)
    stage = Usd.Stage.Open(str(roots))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hero/Rig"))
    joints = list(skel.GetJointsAttr().Get())
    skel.GetJointsAttr().Set(Vt.TokenArray([*joints[:-1], "Stray"]))
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match="2 root joints"):
        read_character(roots)
