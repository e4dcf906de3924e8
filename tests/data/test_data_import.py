"""BVH import into the HumanML3D layout, the dataset loaders and the data CLI."""

import json
import tarfile

import numpy as np
import pytest
import torch
from bvh_fixtures import bandai_namco_bvh
from conftest import shared_path

from pgr2m.cli import main
from pgr2m.data.dataset import MotionDataset, TextMotionSamples, TokenizerWindows
from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.importer import import_bvh, mirror_joints, split_ids
from pgr2m.data.procedural import squat, walk, wave
from pgr2m.data.retarget import PROFILES
from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import T2M

LW, RW = T2M.index("left_wrist"), T2M.index("right_wrist")


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    src = tmp_path_factory.mktemp("bvh")
    clips = {
        "dataset-2_walk_normal_001": walk(seconds=4.0, fps=30.0),
        "dataset-2_wave-right-hand_tired_001": wave(seconds=3.0, fps=30.0, side="right"),
        "dataset-1_bow_happy_001": squat(seconds=3.0, fps=30.0),
    }
    for k in range(2, 9):
        clips[f"dataset-2_walk_normal_{k:03d}"] = walk(seconds=2.5 + 0.25 * k, fps=30.0, turn_deg=10 * k)
    for name, m in clips.items():
        (src / f"{name}.bvh").write_text(bandai_namco_bvh(m.positions))
    (src / "dataset-2_run_normal_001.bvh").write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n}\n")
    out = tmp_path_factory.mktemp("ds")
    report = import_bvh([src], out, "bandai-namco", mirror=True)
    return out, report, clips


def test_layout_and_report(imported):
    out, report, clips = imported
    assert report.source_files == len(clips) + 1 and report.clips == 2 * len(clips)
    assert len(report.failures) == 1 and "dataset-2_run_normal_001.bvh:4: expected 3 numbers" in report.failures[0][1]
    assert not (out / "new_joints" / "dataset-2_run_normal_001.npy").exists()  # nothing written for a failure
    for sub in ("new_joint_vecs", "new_joints", "texts"):
        assert len(list((out / sub).iterdir())) == 2 * len(clips)
    assert np.load(out / "Mean.npy").shape == (263,) and np.load(out / "meta" / "std.npy").shape == (263,)
    info = json.loads((out / "import.json").read_text())
    assert "CC BY-NC 4.0" in info["licence"] and info["clips"] == 2 * len(clips)
    splits = {s: (out / f"{s}.txt").read_text().split() for s in ("train", "val", "test")}
    assert sum(map(len, splits.values())) == 2 * len(clips)
    for ids in splits.values():  # a mirror stays in its clip's split
        for i in ids:
            other = i[1:] if i.startswith("M") else "M" + i
            assert other in ids


def test_imported_motion_matches_its_source(imported):
    out, _, _ = imported
    ref = features_to_joints(joints_to_features(walk(seconds=4.0, fps=20.0).positions))
    got = np.load(out / "new_joints" / "dataset-2_walk_normal_001.npy")
    assert got.shape == ref.shape
    assert np.abs(got - ref).max() < 0.01  # metres; 30 → 20 fps interpolation only
    vecs = np.load(out / "new_joint_vecs" / "dataset-2_walk_normal_001.npy")
    assert np.abs(features_to_joints(vecs) - got).max() < 1e-5


def test_left_right_in_text_match_the_body(imported):
    out, _, _ = imported
    ds = MotionDataset(out, "all")
    for name, side, moving, still in (("dataset-2_wave-right-hand_tired_001", "right", RW, LW),
                                      ("Mdataset-2_wave-right-hand_tired_001", "left", LW, RW)):
        texts = [c.text for c in ds.captions(name)]
        assert all(side in t and ("left" if side == "right" else "right") not in t for t in texts), texts
        j = ds.joints(name)
        assert j[:, moving].std(0).sum() > 3 * j[:, still].std(0).sum()
        assert j[:, moving, 1].max() > j[:, T2M.index("head"), 1].max()  # the waving hand goes above the head


def test_mirror_is_an_involution_and_symmetric():
    m = wave(side="right").positions
    assert np.array_equal(mirror_joints(mirror_joints(m)), m)
    mir = mirror_joints(m)
    assert np.allclose(mir[:, LW, 0], -m[:, RW, 0]) and np.allclose(mir[:, LW, 1], m[:, RW, 1])


def test_split_ids_deterministic_and_proportional():
    ids = [f"clip{i}" for i in range(1000)]
    a, b = split_ids(ids), split_ids(reversed(ids))
    assert a == b
    assert (len(a["train"]), len(a["val"]), len(a["test"])) == (800, 50, 150)


def test_loaders_contracts(imported):
    out, _, _ = imported
    ds = MotionDataset(out, "all")
    assert ds.normalisation == "meta" and ds.feature_dim == 263
    windows = TokenizerWindows(ds, pose_codes=lambda j: np.zeros((j.shape[0], 392), np.float32), window=64)
    motion, pose = windows[0]
    assert motion.shape == (64, 263) and pose.shape == (16, 392) and motion.dtype == torch.float32
    samples = TextMotionSamples(ds)
    for i in range(len(samples)):
        item = samples[i]
        assert item.length % 4 == 0 and 40 <= item.length < 200 and item.motion.shape == (item.length, 263)
        assert isinstance(item.text, str) and item.text


def test_loader_errors(imported, tmp_path):
    out, _, _ = imported
    with pytest.raises(InputError, match="unknown split"):
        MotionDataset(out, "training")
    with pytest.raises(InputError, match="missing split file"):
        MotionDataset(tmp_path, "train")
    bad = tmp_path / "bad"
    (bad / "new_joint_vecs").mkdir(parents=True)
    (bad / "train.txt").write_text("x\n")
    np.save(bad / "Mean.npy", np.zeros(263, np.float32))
    np.save(bad / "Std.npy", np.ones(263, np.float32))
    np.save(bad / "new_joint_vecs" / "x.npy", np.zeros((50, 200), np.float32))
    with pytest.raises(InputError, match=r"x\.npy: features have shape \(50, 200\); expected \(T, 263\)"):
        MotionDataset(bad, "train").features("x")
    arr = np.zeros((50, 263), np.float32)
    arr[4, 4] = np.nan
    np.save(bad / "new_joint_vecs" / "x.npy", arr)
    with pytest.raises(InputError, match="NaN"):
        MotionDataset(bad, "train").features("x")


def test_cli_import_and_info(tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    (src / "dataset-2_raise-up-left-hand_active_001.bvh").write_text(bandai_namco_bvh(walk(seconds=3.0,
                                                                                           fps=30.0).positions))
    archive = tmp_path / "clips.tar.xz"
    with tarfile.open(archive, "w:xz") as tar:
        tar.add(src / "dataset-2_raise-up-left-hand_active_001.bvh", arcname="d/data/a.bvh")
    rc = main(["data", "import-bvh", str(src), str(archive), "--out", str(tmp_path / "ds"), "--workers", "1",
               "--quiet"])
    assert rc == 0
    assert "imported 2 clips from 2 files" in capsys.readouterr().out
    assert main(["data", "info", str(tmp_path / "ds")]) == 0
    assert "clips" in capsys.readouterr().out
    # a second import into the dataset replaced its splits and Mean/Std silently (an audit): refused, or --overwrite
    again = ["data", "import-bvh", str(src), "--out", str(tmp_path / "ds"), "--workers", "1", "--quiet"]
    assert main(again) == 2 and "is not empty" in capsys.readouterr().err
    assert main([*again, "--overwrite"]) == 0
    capsys.readouterr()
    assert main(["data", "import-bvh", str(tmp_path / "nope"), "--out", str(tmp_path / "x")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_real_wave_right_hand_moves_the_right_wrist(tmp_path):
    arch = shared_path("data", "bandai-namco", "bandai-namco-2.tar.xz")
    src = tmp_path / "src"
    src.mkdir()
    wanted = {"wave-right-hand": None, "wave-left-hand": None}
    with tarfile.open(arch) as tar:
        for m in tar:
            for k in wanted:
                if wanted[k] is None and f"_{k}_normal_" in m.name and m.name.endswith(".bvh"):
                    (src / m.name.split("/")[-1]).write_bytes(tar.extractfile(m).read())
                    wanted[k] = m.name
            if all(wanted.values()):
                break
    out = tmp_path / "ds"
    import_bvh([src], out, "bandai-namco")
    ds = MotionDataset(out, "all")
    for name in ds.names:
        j = ds.joints(name)
        right, left = j[:, RW].std(0).sum(), j[:, LW].std(0).sum()
        if "wave-right-hand" in name:
            assert right > 2 * left and all("right" in c.text for c in ds.captions(name))
        else:
            assert left > 2 * right and all("left" in c.text for c in ds.captions(name))


def _renamed(text: str, mapping: dict[str, str]) -> str:
    import re

    return re.sub(r"\b(ROOT|JOINT) (\S+)", lambda m: f"{m.group(1)} {mapping.get(m.group(2), m.group(2))}", text)


@pytest.mark.parametrize("profile, mapping", [
    ("mixamo", {"Hips": "mixamorig:Hips", "Spine": "mixamorig:Spine", "Chest": "mixamorig:Spine2",
                "Neck": "mixamorig:Neck", "Head": "mixamorig:Head",
                **{f"{bn}_{s}": f"mixamorig:{side}{mx}" for s, side in (("L", "Left"), ("R", "Right"))
                   for bn, mx in (("Shoulder", "Shoulder"), ("UpperArm", "Arm"), ("LowerArm", "ForeArm"),
                                  ("Hand", "Hand"), ("UpperLeg", "UpLeg"), ("LowerLeg", "Leg"), ("Foot", "Foot"),
                                  ("Toes", "ToeBase"))}}),
])
def test_other_profiles_and_json_maps(tmp_path, profile, mapping):
    """A Mixamo-named file (spine1 from Spine1 is absent: derived through a JSON map instead) imports the same."""
    text = _renamed(bandai_namco_bvh(walk(seconds=3.0, fps=30.0).positions), mapping)
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "clip.bvh").write_text(text)
    user_map = {"name": "my-mixamo", "metres_per_unit": 0.01,
                "joints": {**{k: v.a for k, v in PROFILES[profile].joints.items()},
                           "spine1": "Spine", "spine2": {"lerp": ["Spine", "Spine2", 0.5]}, "spine3": "Spine2"}}
    (tmp_path / "map.json").write_text(json.dumps(user_map))
    rep = import_bvh([tmp_path / "src"], tmp_path / "out", tmp_path / "map.json")
    assert rep.clips == 1 and not rep.failures
    ref = features_to_joints(joints_to_features(walk(seconds=3.0, fps=20.0).positions))
    got = np.load(tmp_path / "out" / "new_joints" / "clip.npy")
    assert np.abs(got - ref).max() < 0.01
    # the built-in profile wants Spine1, which this file lacks: a clear failure naming it
    with pytest.raises(InputError, match=r"no clip could be imported.*Spine1"):
        import_bvh([tmp_path / "src"], tmp_path / "out2", profile)
    (tmp_path / "bad.json").write_text(json.dumps({"joints": {"pelvis": "Hips"}}))
    with pytest.raises(InputError, match="missing T2M joints"):
        import_bvh([tmp_path / "src"], tmp_path / "out3", tmp_path / "bad.json")
