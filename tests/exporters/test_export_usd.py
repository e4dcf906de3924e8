"""USD export, read back through UsdSkel (an independent evaluator of the skeleton) and pxr.UsdValidation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from motion_cases import CASES

from pgr2m.errors import InputError
from pgr2m.exporters import export, prepare, resolve_options
from pgr2m.exporters.mannequin import skin
from pgr2m.exporters.rig import expected_positions, mannequin_for
from pgr2m.geometry.rotations import qrot

pxr = pytest.importorskip("pxr", reason="USD export needs usd-core (pip install 'pgr2m[usd]')")
from pxr import Usd, UsdGeom, UsdSkel, UsdValidation  # noqa: E402


def skel_query(stage):
    root = UsdSkel.Root(stage.GetDefaultPrim())
    assert root, "the defaultPrim is a SkelRoot"
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(root.GetPath().AppendChild("Skeleton")))
    return cache, cache.GetSkelQuery(skel)


def usd_world_positions(stage) -> np.ndarray:
    """(T, J, 3) joint world positions, stage units and axes, at every time code from start to end."""
    _, query = skel_query(stage)
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    out = []
    for t in range(start, end + 1):
        mats = query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(t)))
        out.append([list(m.ExtractTranslation()) for m in mats])
    return np.array(out)


def validation_errors(stage) -> list[str]:
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [
        f"{e.GetName()}: {e.GetMessage()}"
        for e in ctx.Validate(stage)
        if e.GetType() == UsdValidation.ValidationErrorType.Error
    ]


@pytest.mark.parametrize("name", sorted(CASES))
def test_usdskel_world_positions_within_10um(tmp_path, name):
    m = CASES[name]
    path = export(m, tmp_path / f"{name}.usda")
    stage = Usd.Stage.Open(str(path))
    got = usd_world_positions(stage)
    assert got.shape == m.positions.shape
    assert np.abs(got - m.positions).max() < 1e-5
    _, query = skel_query(stage)
    ok, why = query.GetTopology().Validate()
    assert ok, why
    assert validation_errors(stage) == []


@pytest.mark.parametrize("suffix", [".usdc", ".usdz"])
def test_crate_and_package(tmp_path, suffix):
    m = CASES["wave"]
    path = export(m, tmp_path / f"w{suffix}")
    stage = Usd.Stage.Open(str(path))
    assert np.abs(usd_world_positions(stage) - m.positions).max() < 1e-5
    assert validation_errors(stage) == []
    if suffix == ".usdz":
        import zipfile

        with zipfile.ZipFile(path) as z:
            assert [i.filename for i in z.infolist()] == ["character.usdc"]


@pytest.mark.parametrize("target", ["maya", "unreal", "omniverse"])
def test_presets_units_axes_and_ground_root(tmp_path, target):
    m = CASES["walk"]
    opts = resolve_options(target, fps="native")
    path = export(m, tmp_path / f"{target}.usda", target=target, fps="native")
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == opts.up_axis
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(opts.meters_per_unit)
    got = usd_world_positions(stage)
    want = expected_positions(m, opts)
    if opts.root_motion == "ground":
        assert np.allclose(got[:, 0, 1 if opts.up_axis == "Y" else 2], 0.0, atol=1e-4)  # on the floor
        got = got[:, 1:]
    assert np.abs(got - want).max() < 1e-5 * opts.scale
    assert validation_errors(stage) == []


def test_stage_metadata_and_samples(tmp_path):
    m = CASES["walk"].with_metadata(seed=7, model_hash="abc123")
    path = export(m, tmp_path / "w.usda", fps=30, rest_frame=True)
    rig = prepare(m, fps=30, rest_frame=True)
    stage = Usd.Stage.Open(str(path))
    layer = stage.GetRootLayer()
    for key in (
        "upAxis",
        "metersPerUnit",
        "timeCodesPerSecond",
        "startTimeCode",
        "endTimeCode",
        "defaultPrim",
    ):
        assert layer.pseudoRoot.HasInfo(key), f"{key} is authored explicitly"
    assert stage.GetTimeCodesPerSecond() == 30
    assert stage.GetEndTimeCode() == rig.num_frames - 1
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Animation"))
    times = [
        anim.GetTranslationsAttr().GetTimeSamples(),
        anim.GetRotationsAttr().GetTimeSamples(),
        anim.GetScalesAttr().GetTimeSamples(),
    ]
    assert times[0] == times[1] == times[2] == [float(t) for t in range(rig.num_frames)]
    info = stage.GetDefaultPrim().GetCustomDataByKey("pgr2m")
    assert info["text"] == "a person walks forward" and info["seed"] == 7 and info["model_hash"] == "abc123"
    assert np.abs(usd_world_positions(stage) - rig.world_positions()).max() < 1e-5
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    joints = list(skel.GetJointsAttr().Get())
    assert joints[:2] == ["pelvis", "pelvis/left_hip"]
    assert all(j.rsplit("/", 1)[0] in joints[:i] for i, j in enumerate(joints) if "/" in j), "parents first"


def test_mannequin_is_bound_and_skins(tmp_path):
    m = CASES["wave"]
    stage = Usd.Stage.Open(str(export(m, tmp_path / "w.usdc")))
    cache, query = skel_query(stage)
    binding = cache.ComputeSkelBinding(
        UsdSkel.Root(stage.GetDefaultPrim()),
        UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton")),
        Usd.PrimDefaultPredicate,
    )
    skinning = binding.GetSkinningTargets()
    assert len(skinning) == 1 and skinning[0].HasJointInfluences()
    assert skinning[0].GetNumInfluencesPerComponent() == 4
    # UsdSkel's linear blend skinning at the last frame moves rigidly bound vertices with their joint
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Character/Mannequin"))
    pts = np.array(mesh.GetPointsAttr().Get(), dtype=np.float64)
    end = Usd.TimeCode(stage.GetEndTimeCode())
    xforms = query.ComputeSkinningTransforms(end)
    skinned = mesh.GetPointsAttr().Get()
    assert skinning[0].ComputeSkinnedPoints(xforms, skinned, end)
    skinned = np.array(skinned, dtype=np.float64)
    rig = prepare(m)
    wpos, wrot = rig.world_transforms()
    rest = rig.rest_world_positions()
    idx = np.array(UsdSkel.BindingAPI(mesh.GetPrim()).GetJointIndicesPrimvar().Get()).reshape(-1, 4)
    wts = np.array(UsdSkel.BindingAPI(mesh.GetPrim()).GetJointWeightsPrimvar().Get()).reshape(-1, 4)
    rigid = wts[:, 0] > 0.9999
    assert rigid.mean() > 0.5
    j = idx[rigid, 0]
    want = wpos[-1, j] + qrot(torch.from_numpy(wrot[-1, j]), torch.from_numpy(pts[rigid] - rest[j])).numpy()
    assert np.abs(skinned[rigid] - want).max() < 1e-5
    moved = np.linalg.norm(skinned - pts, axis=1)
    assert moved.max() > 0.3, "the wave moves the mesh"
    # our own skinning (for the renderer) agrees with UsdSkel's on every vertex
    ours = skin(mannequin_for(rig, 12), rest, wpos[-1:], wrot[-1:])[0]
    assert np.abs(ours - skinned).max() < 1e-4


def test_mixamo_names_are_refused_for_usd(tmp_path):
    with pytest.raises(InputError, match="naming 'mixamo'.*use naming 'humanik'"):
        export(CASES["walk"], tmp_path / "w.usda", naming="mixamo")
    assert not list(tmp_path.iterdir())


def test_deterministic_bytes(tmp_path):
    m = CASES["squat"]
    a = export(m, tmp_path / "a.usda").read_bytes()
    b = export(m, tmp_path / "b.usda").read_bytes()
    assert a == b


def test_metadata_with_nul_is_not_cut(tmp_path):
    """USD cuts a string at a NUL: the provenance arrives without it, whole, and a NaN as its name."""
    m = CASES["squat"].with_metadata(text="squats\x00 low", model_hash="ab\x00cd", seed=float("nan"))
    stage = Usd.Stage.Open(str(export(m, tmp_path / "s.usda")))
    info = stage.GetPrimAtPath("/Character").GetCustomData()["pgr2m"]
    assert (info["text"], info["model_hash"], info["seed"]) == ("squats low", "abcd", "nan")
    assert json.loads(info["metadata_json"])["text"] == "squats low"
    # bytes that were not UTF-8, an integer past 64 bits, 500 levels of nesting, a 20 MB string: internal errors
    # (UnicodeEncodeError, OverflowError, RecursionError) or a 100 MB file before
    deep: dict = {}
    d = deep
    for _ in range(500):
        d["x"] = {}
        d = d["x"]
    m = CASES["squat"].with_metadata(text="squats \udcff low", seed=10**40, deep=deep, note="y" * 2_000_000)
    path = export(m, tmp_path / "odd.usda")
    odd = Usd.Stage.Open(str(path))
    info = odd.GetPrimAtPath("/Character").GetCustomData()["pgr2m"]
    assert info["text"] == "squats \ufffd low" and info["seed"] == str(10**40)
    assert path.stat().st_size < 1_000_000
