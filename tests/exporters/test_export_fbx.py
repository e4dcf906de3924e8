"""FBX export (Blender's FBX exporter, headless bpy) checked with an independent reader, ufbx.

Needs Blender's bpy (``python -m pgr2m.exporters.fbx --install``) and the ``ufbx`` package (dev extra);
skipped with the reason otherwise. ufbx runs in a child process: its Python binding can crash at interpreter
exit, which must not take pytest with it. The Blender re-import check is tools/blender_interop.py (slow tier).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pgr2m.data.procedural import walk
from pgr2m.errors import MissingExtraError
from pgr2m.exporters import export, prepare

READER = textwrap.dedent(
    """
    import json, os, sys
    import ufbx

    path, fps, names = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3])
    scene = ufbx.load_file(path)
    settings = scene.settings
    axes = settings.axes
    stacks = scene.anim_stacks
    stack = stacks[0]
    anim = stack.anim
    n = int(round((stack.time_end - stack.time_begin) * fps)) + 1
    frames, keep = [], []  # keep every binding object alive: freeing one early can crash the binding
    for k in range(n):
        ev = scene.evaluate(anim, stack.time_begin + k / fps)
        found = [ev.find_node(name) for name in names]
        mats = [node.node_to_world for node in found]
        frames.append([[m.c3.x, m.c3.y, m.c3.z] for m in mats])
        keep.append((ev, found, mats))
    nodes = scene.nodes
    meshes = scene.meshes
    skins = []
    for mesh in meshes:
        deformers = mesh.skin_deformers
        skins.append([mesh.num_vertices, [len(d.clusters) for d in deformers]])
    out = {"unit_meters": settings.unit_meters, "fps": settings.frames_per_second,
           "up": axes.up.name, "front": axes.front.name, "time_begin": stack.time_begin,
           "frames": frames, "nodes": [nd.name for nd in nodes], "meshes": skins}
    print("UFBX " + json.dumps(out), flush=True)
    os._exit(0)
    """
)


def _blender_or_skip():
    from pgr2m.exporters.fbx import blender_python

    try:
        return blender_python()
    except MissingExtraError as exc:
        pytest.skip(f"Blender's bpy is not installed (FBX export): {exc}")


def _read(path, fps, names) -> dict:
    if importlib.util.find_spec("ufbx") is None:
        pytest.skip("the ufbx package (independent FBX reader, dev extra) is not installed")
    proc = subprocess.run(
        [sys.executable, "-c", READER, str(path), str(fps), json.dumps(list(names))],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("UFBX ")]
    assert lines, f"ufbx could not read {path}: {proc.stderr[-2000:]}"
    return json.loads(lines[-1][5:])


def test_missing_blender_is_one_clear_line(monkeypatch, tmp_path):
    monkeypatch.setenv("PGR2M_BLENDER_PYTHON", sys.executable)  # an interpreter without bpy
    if importlib.util.find_spec("bpy") is not None:
        pytest.skip("bpy is importable in the test interpreter itself")
    with pytest.raises(MissingExtraError, match=r"cannot import bpy.*--install"):
        export(walk(seconds=0.5), tmp_path / "w.fbx")
    assert not (tmp_path / "w.fbx").exists()
    # several outputs on the command line: none is written (the .bvh was, then the FBX failed; an audit)
    from pgr2m.cli import main

    walk(seconds=0.5).save(tmp_path / "w.npz")
    assert main(["export", str(tmp_path / "w.npz"), str(tmp_path / "a.bvh"), str(tmp_path / "a.fbx")]) == 2
    assert not (tmp_path / "a.bvh").exists() and not (tmp_path / "a.fbx").exists()


def test_a_file_that_is_no_binary_fbx_is_refused_before_blender_starts(monkeypatch, tmp_path):
    """Empty, ASCII, foreign files and folders named .fbx: one line each, saying what the file is, and Blender is
    never started (no interpreter is needed for the check)."""
    from pgr2m.character import read_character
    from pgr2m.errors import InputError
    from pgr2m.exporters.fbx import FBX_MAGIC

    monkeypatch.setenv("PGR2M_BLENDER_PYTHON", "/nonexistent/python")   # starting Blender would fail otherwise
    cases = {"empty.fbx": (b"", "empty file"), "ascii.fbx": (b"; FBX 6.1.0 project file\n", "an ASCII FBX"),
             "png.fbx": (b"\x89PNG\r\n\x1a\n" + bytes(16), "not an FBX file"), "folder.fbx": (None, "not a regular file")}
    for name, (data, said) in cases.items():
        if data is None:
            (tmp_path / name).mkdir()
        else:
            (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match=said):
            read_character(tmp_path / name)
    (tmp_path / "binary.fbx").write_bytes(FBX_MAGIC + bytes(64))   # past the check: Blender is looked for
    with pytest.raises(MissingExtraError):
        read_character(tmp_path / "binary.fbx")


def test_a_blender_failure_is_told_by_its_error_line():
    """Not the traceback's last three lines (source, carets, error) joined: the error's own words."""
    from pgr2m.exporters.fbx import blender_error

    err = ('Traceback (most recent call last):\n  File "inner.py", line 9, in <module>\n'
           '    ret = _op_call(self.idname_py(), kw)\n          ^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^\n'
           "RuntimeError: Error: Couldn't open file 'a.fbx' (failed to read complete nested block)\n")
    proc = subprocess.CompletedProcess([], 1, "", err)
    assert blender_error(proc) == "Couldn't open file 'a.fbx' (failed to read complete nested block)"
    assert blender_error(subprocess.CompletedProcess([], 1, "", "the FBX has no armature (skeleton)\n")) == (
        "the FBX has no armature (skeleton)")
    assert blender_error(subprocess.CompletedProcess([], -9, "", "")) == "no message"


def _check(tmp_path, target: str, **options):
    _blender_or_skip()
    motion = walk(seconds=2.0, turn_deg=90.0)
    rig = prepare(motion, target, **options)
    path = export(motion, tmp_path / f"walk_{target}.fbx", target, **options)
    got = _read(path, rig.fps, rig.joint_names)
    # units and frame rate as the preset says
    assert got["unit_meters"] == pytest.approx(rig.meters_per_unit)
    assert got["fps"] == pytest.approx(rig.fps)
    assert got["up"].endswith("POSITIVE_Y" if rig.up_axis == "Y" else "POSITIVE_Z")
    assert got["front"].endswith("POSITIVE_Z" if rig.up_axis == "Y" else "NEGATIVE_Y")
    assert got["time_begin"] == pytest.approx(0.0)
    # every written frame, every joint: world positions within 1 mm of what the rig (the Motion) says
    frames = np.array(got["frames"])
    want = rig.world_positions()
    assert frames.shape == want.shape
    err_mm = np.abs(frames - want).max() * rig.meters_per_unit * 1000.0
    assert err_mm < 1.0, f"{target}: FBX joint positions off by {err_mm:.3f} mm"
    # the character: one skinned mannequin, a skin cluster per joint, no stray objects
    assert len(got["meshes"]) == 1 and got["meshes"][0][0] > 100
    assert got["meshes"][0][1] == [rig.num_joints]
    assert set(got["nodes"]) - {""} == {"Armature", "Mannequin", *rig.joint_names}
    return path


def test_fbx_unreal_preset_matches_motion(tmp_path):
    """Z up, centimetres, 30 fps, a ground root joint: the hardest preset."""
    _check(tmp_path, "unreal")


@pytest.mark.slow
@pytest.mark.parametrize("target", ["blender", "maya", "unity"])
def test_fbx_presets_match_motion(tmp_path, target):
    _check(tmp_path, target)


@pytest.mark.slow
def test_fbx_is_deterministic_and_mixamo_names(tmp_path):
    _blender_or_skip()
    motion = walk(seconds=1.0)
    a = export(motion, tmp_path / "a.fbx", "unity", naming="mixamo")
    b = export(motion, tmp_path / "b.fbx", "unity", naming="mixamo")
    assert a.read_bytes() == b.read_bytes()
    got = _read(a, 30.0, ["mixamorig:Hips"])
    assert "mixamorig:LeftHand" in got["nodes"]


def _retarget_fbx(tmp_path, style: str, target: str):
    from pgr2m.character import retarget_to_file
    from pgr2m.character.procedural import make_character, write_character

    _blender_or_skip()
    motion = walk(seconds=2.0, turn_deg=90.0)
    src = write_character(make_character(style, pose="A"), tmp_path / f"{style}.glb")
    out, res = retarget_to_file(motion, src, tmp_path / f"{style}.fbx", target)
    got = _read(out, res.fps, res.character.joint_names)
    frames = np.array(got["frames"]) * got["unit_meters"]  # metres, the file's axes
    want = res.positions.copy()
    if target == "unreal":                        # root motion "ground": the root goes along the floor under the
        ch = res.character                        # pelvis (the transfer leaves it at rest; the pelvis travels)
        root, pelvis = ch.joint_names.index("root"), res.joint_map.mapped()["pelvis"]
        travel = (res.positions[:, pelvis] - ch.rest_positions[pelvis]) * np.array([1.0, 0.0, 1.0])
        want[:, root] = ch.rest_positions[root] + travel
        want = np.stack((want[..., 0], -want[..., 2], want[..., 1]), -1)
    assert frames.shape == want.shape
    err_mm = np.abs(frames - want).max() * 1000.0
    assert err_mm < 1.0, f"retargeted FBX off by {err_mm:.3f} mm"
    # the character's own mesh (the procedural body), skinned to every one of its joints
    assert len(got["meshes"]) == 1 and got["meshes"][0][1] == [res.character.num_joints]
    assert {"Armature", "Body"} <= set(got["nodes"])


def test_retargeted_fbx_carries_the_characters_mesh(tmp_path):
    """A Mixamo-named GLB character (0.01-scaled Armature over centimetres) → FBX for Unity."""
    _retarget_fbx(tmp_path, "mixamo", "unity")


def test_a_character_under_a_moved_parent_stays_there_in_fbx(tmp_path):
    """A GLB character whose Armature hangs under a layout node moved (1, 0, 2) m and turned 180° about +Y: the
    FBX walk starts where the character stands and goes the way it faces, as the GLB does (Blender's scene kept
    the armature but dropped the parent node, and with it the placement: the walk started 2 m off, backwards)."""
    from pgr2m.character import retarget_to_file
    from pgr2m.character.procedural import make_character, write_character
    from pgr2m.character.skeleton import parse_glb
    from pgr2m.character.writers import _glb

    _blender_or_skip()
    src = write_character(make_character("mixamo"), tmp_path / "m.glb")
    doc, binary = parse_glb(src.read_bytes(), str(src))
    arm = next(i for i, n in enumerate(doc["nodes"]) if n.get("name") == "Armature")
    doc["nodes"].append({"name": "Layout", "translation": [1.0, 0.0, 2.0], "rotation": [0.0, 1.0, 0.0, 0.0],
                         "children": [arm]})
    scene = doc["scenes"][doc.get("scene", 0)]["nodes"]
    scene[scene.index(arm)] = len(doc["nodes"]) - 1
    placed = tmp_path / "placed.glb"
    placed.write_bytes(_glb(doc, binary))
    out, res = retarget_to_file(walk(seconds=2.0), placed, tmp_path / "placed.fbx", "unity")
    pelvis = res.joint_map.mapped()["pelvis"]
    start = res.character.rest_positions[pelvis]
    assert np.abs(start[[0, 2]] - [1.0, 2.0]).max() < 0.05                       # the GLB stands there
    got = _read(out, res.fps, res.character.joint_names)
    frames = np.array(got["frames"]) * got["unit_meters"]
    assert np.abs(frames - res.positions).max() < 1e-3                            # and so does the FBX
    assert np.linalg.norm((frames[0, pelvis] - start)[[0, 2]]) < 0.02
    assert frames[-1, pelvis, 2] - frames[0, pelvis, 2] < -1.0                    # walking along −Z, as it faces


@pytest.mark.slow
def test_retargeted_fbx_unreal(tmp_path):
    _retarget_fbx(tmp_path, "unreal", "unreal")


def test_target_picks_the_recommended_format(tmp_path, capsys):
    from pgr2m.cli import main
    from pgr2m.exporters.presets import RECOMMENDED_FORMAT

    walk(seconds=1.0).save(tmp_path / "w.npz")
    assert main(["export", str(tmp_path / "w.npz"), str(tmp_path / "for_blender"), "--target", "blender"]) == 0
    assert (tmp_path / "for_blender.glb").exists() and RECOMMENDED_FORMAT["blender"] == ".glb"
    assert main(["export", str(tmp_path / "w.npz"), str(tmp_path / "for_omni"), "--target", "omniverse"]) == 0
    assert (tmp_path / "for_omni.usdc").exists()
    assert RECOMMENDED_FORMAT["maya"] == RECOMMENDED_FORMAT["unreal"] == RECOMMENDED_FORMAT["unity"] == ".fbx"
    assert main(["export", str(tmp_path / "w.npz"), str(tmp_path / "none")]) == 2  # no target: still an error
    assert "unknown export format '(no extension)'" in capsys.readouterr().err
