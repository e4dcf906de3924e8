"""glTF/GLB export: the Khronos glTF-Validator reports no errors, and our own reader gives the positions back."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from gltf_reader import read_gltf_positions
from gltf_validator import assert_valid
from motion_cases import CASES

from pgr2m.exporters import export, prepare, to_glb


@pytest.mark.parametrize("name", sorted(CASES))
def test_glb_validates_and_reads_back_within_10um(tmp_path, name):
    m = CASES[name]
    path = export(m, tmp_path / f"{name}.glb")
    report = assert_valid(path)
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    back = read_gltf_positions(path)
    assert back.joint_names == m.joint_names
    assert np.allclose(back.times, np.arange(m.num_frames) / m.fps, atol=1e-6)
    assert np.abs(back.positions - m.positions).max() < 1e-5


def test_gltf_text_with_ground_root_and_resampling(tmp_path):
    m = CASES["walk"]
    # Z up and centimetres are ignored for glTF; the ground root and 30 fps stay
    path = export(m, tmp_path / "w.gltf", target="unreal")
    report = assert_valid(path)
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"][:5]
    rig = prepare(m, target="unreal", up_axis="Y", units="m")
    back = read_gltf_positions(path)
    assert back.joint_names[0] == "root" and len(back.joint_names) == 23
    assert np.abs(back.positions - rig.world_positions()).max() < 1e-5
    assert np.allclose(back.times, np.arange(rig.num_frames) / 30.0, atol=1e-5)
    # the same duration, T / fps (40 frames at 20 fps: 60 at 30), the last pose held where the frames run past it
    assert rig.num_frames == 60 and back.times[-1] < m.num_frames / m.fps
    last = prepare(m, target="unreal", up_axis="Y", units="m", fps=m.fps).world_positions()[-1]
    np.testing.assert_allclose(back.positions[-1], last, atol=1e-5)


def test_structure_and_provenance():
    m = CASES["wave"].with_metadata(seed=3, model_hash="deadbeef")
    data = to_glb(m, naming="humanik")
    magic, version, length = struct.unpack_from("<III", data)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20 : 20 + jlen])
    assert doc["asset"]["extras"]["seed"] == 3 and doc["asset"]["extras"]["model_hash"] == "deadbeef"
    assert doc["asset"]["extras"]["text"] == m.metadata["text"]
    skin = doc["skins"][0]
    assert len(skin["joints"]) == 22 and doc["nodes"][skin["skeleton"]]["name"] == "Hips"
    channels = doc["animations"][0]["channels"]
    paths = sorted({c["target"]["path"] for c in channels})
    assert paths == ["rotation", "translation"]
    assert sum(c["target"]["path"] == "translation" for c in channels) == 1  # root translation only
    prim = doc["meshes"][0]["primitives"][0]
    assert set(prim["attributes"]) == {"POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0"}
    assert to_glb(m, naming="humanik") == data, "deterministic"


def test_metadata_with_nan_and_nul_gives_valid_json(tmp_path):
    """Free-form metadata (a NaN, an inf in a nested dict, NUL in a string) reaches the file as strict JSON."""
    m = CASES["wave"].with_metadata(text="waves\x00 hello", seed=float("nan"), note={"x": float("inf")})
    path = export(m, tmp_path / "w.glb")
    report = assert_valid(path)
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    data = path.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20 : 20 + jlen], parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    extras = doc["asset"]["extras"]
    assert extras["text"] == "waves hello" and extras["seed"] == "nan"
    assert json.loads(extras["metadata_json"])["note"] == {"x": "inf"}
    assert doc["animations"][0]["name"] == "waves hello"


def test_without_mannequin(tmp_path):
    path = export(CASES["squat"], tmp_path / "s.glb", mannequin=False)
    assert_valid(path)
    back = read_gltf_positions(path)
    assert np.abs(back.positions - CASES["squat"].positions).max() < 1e-5


@pytest.mark.shared
def test_real_humanml3d_clip_all_formats(tmp_path):
    """A real HumanML3D clip (a fast tennis serve) through every format, each read back within 10 µm."""
    from conftest import shared_path

    from pgr2m.data.motion_io import load_motion

    m = load_motion(shared_path("data", "humanml3d-sample", "new_joints", "012314.npy"))
    glb = export(m, tmp_path / "t.glb")
    assert_valid(glb)
    assert np.abs(read_gltf_positions(glb).positions - m.positions).max() < 1e-5
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(export(m, tmp_path / "t.bvh")))
    joints = {j.Name: j for j, *_ in root.layout()}
    for f in (0, 25, m.num_frames - 1):
        root.loadPose(f)
        got = np.array([list(joints[n].PositionWorld) for n in m.joint_names])
        assert np.abs(got - m.positions[f]).max() < 1e-5
    pytest.importorskip("pxr")
    from pxr import Usd
    from test_export_usd import usd_world_positions, validation_errors

    stage = Usd.Stage.Open(str(export(m, tmp_path / "t.usdc")))
    assert np.abs(usd_world_positions(stage) - m.positions).max() < 1e-5
    assert validation_errors(stage) == []


def test_writer_registry_dispatches_on_the_suffix(tmp_path):
    from pgr2m.data.procedural import walk
    from pgr2m.errors import InputError
    from pgr2m.exporters import FORMATS, WRITERS, to_bvh, to_gltf

    m = walk(seconds=0.5)
    assert set(WRITERS) == set(FORMATS) and {w.format for w in WRITERS.values()} >= {"bvh", "usd", "glb", "gltf"}
    assert export(m, tmp_path / "a.GLB").read_bytes() == to_glb(m)  # suffixes are case-blind
    assert export(m, tmp_path / "a.gltf").read_text(encoding="utf-8") == to_gltf(m)
    assert export(m, tmp_path / "a.bvh", rotation_order="XYZ").read_text(encoding="utf-8") == to_bvh(
        m, rotation_order="XYZ"
    )
    with pytest.raises(InputError, match=r"unknown export format '\.obj'.*\.bvh, \.usda"):
        export(m, tmp_path / "a.obj")
