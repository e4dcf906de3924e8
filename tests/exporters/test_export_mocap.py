"""Exports match the Motion's joints at every frame, to the IK's real precision (≤ 1e-4 m), for mocap of every
root convention and for generated (realised) joints — read back by UsdSkel, bvhio, our own BVH reader and the
glTF reader.
"""

from __future__ import annotations

import subprocess
import sys
import tarfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from bvh_fixtures import bandai_namco_bvh
from gltf_reader import read_gltf_positions

from pgr2m.cli import main
from pgr2m.data.motion_io import load_motion
from pgr2m.data.procedural import walk
from pgr2m.exporters import export, fit, prepare
from pgr2m.exporters.rig import exact_fps
from pgr2m.geometry.realise import realise, realise_joints
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion

EXACT_M = 1e-4
REPO = Path(__file__).resolve().parents[2]


def readback(m: Motion, tmp_path: Path, stem: str, **options) -> dict[str, np.ndarray]:
    """World positions (T, J, 3) in metres of m's joints, per reader, from files exported with ``options``."""
    out: dict[str, np.ndarray] = {}
    bvh = export(m, tmp_path / f"{stem}.bvh", **options)
    scale = 0.01 if options.get("units") == "cm" else 1.0
    ours = load_motion(bvh)
    out["pgr2m BVH reader"] = ours.positions[:, [ours.joint_names.index(n) for n in m.joint_names]]
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(bvh))
    joints = {j.Name: j for j, *_ in root.layout()}
    got = np.empty(m.positions.shape)
    for f in range(m.num_frames):
        root.loadPose(f)
        got[f] = [list(joints[n].PositionWorld) for n in m.joint_names]
    out["bvhio"] = got * scale
    glb = read_gltf_positions(export(m, tmp_path / f"{stem}.glb", **options))
    out["glTF reader"] = glb.positions[:, [glb.joint_names.index(n) for n in m.joint_names]]
    pytest.importorskip("pxr")
    from pxr import Usd
    from test_export_usd import usd_world_positions

    stage = Usd.Stage.Open(str(export(m, tmp_path / f"{stem}.usda", **options)))
    out["UsdSkel"] = usd_world_positions(stage) * scale
    return out


def assert_exact(m: Motion, tmp_path: Path, stem: str, **options) -> None:
    for reader, got in readback(m, tmp_path, stem, **options).items():
        assert got.shape == m.positions.shape, reader
        err = np.abs(got - m.positions).max()
        assert err <= EXACT_M, f"{reader}: {err * 1000:.4f} mm off the motion's joints"


@pytest.mark.parametrize("root", ["origin", "floor", "none"])
def test_mocap_root_conventions_export_exactly(tmp_path, root):
    """A static root with travelling Hips, a root on the floor under the hips, and Hips as the root; cm offsets,
    End Sites beyond the leaves, a "Frame Time: 0.0333333" header."""
    src = walk(seconds=2.0, fps=30.0, turn_deg=60.0)
    path = tmp_path / f"{root}.bvh"
    path.write_text(bandai_namco_bvh(src.positions, fps=30.0, root=root, end_site_cm=7.5))
    m = load_motion(path)
    hips = m.joint_names.index("Hips")
    assert np.abs(m.positions[:, hips] - src.positions[:, 0]).max() < 1e-5  # the file is what we think
    if root == "origin":
        assert np.abs(m.positions[:, 0]).max() == 0.0
    ik = fit(m)
    assert ik.position_error_m.max() <= EXACT_M
    assert (hips in ik.animated[1:]) == (root != "none")  # a translating Hips below a separate root
    rig = prepare(m, ik=ik)
    assert rig.fps == 30.0  # not 30.00003
    assert np.abs(rig.world_positions() - m.positions).max() <= EXACT_M
    # the source's proportions: every bone keeps the file's length
    bones = [k for k in range(1, m.num_joints) if k not in ik.animated]
    want = np.linalg.norm(m.positions[0, bones] - m.positions[0, [m.parents[k] for k in bones]], axis=-1)
    assert np.allclose(np.linalg.norm(ik.offsets[bones], axis=-1), want, atol=1e-5)
    assert_exact(m, tmp_path, root)
    assert_exact(m, tmp_path, root + "_cm", units="cm", rotation_order="XYZ")
    for mode in ("ground", "in_place"):  # other root modes stay exact up to the travel they remove
        w = prepare(m, ik=ik, root_motion=mode).world_positions()
        w = w[:, 1:] if mode == "ground" else w
        if mode == "in_place":
            assert np.abs(w[:, hips, [0, 2]]).max() < 1e-9
        else:
            assert np.abs(w - m.positions).max() <= EXACT_M


def test_ground_root_bvh_has_pelvis_position_channels(tmp_path):
    m = walk(seconds=2.0)
    path = export(m, tmp_path / "g.bvh", target="unreal", fps="native")
    text = path.read_text()
    assert "ROOT root" in text and text.count("CHANNELS 6") == 2
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, *_ in root.layout()}
    for f in (0, 17, m.num_frames - 1):
        root.loadPose(f)
        got = np.array([list(joints[n].PositionWorld) for n in m.joint_names]) / 100.0  # cm, Z up
        want = m.positions[f] @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T
        assert np.abs(got - want).max() <= EXACT_M


def _drifting(m: Motion, degrees: float = 12.0) -> Motion:
    """Like decoder output: the hips and the collars swing up and down about the pelvis / chest, both sides
    together, against the spine (the angles a rig keeps fixed)."""
    pos = m.positions.astype(np.float64).copy()
    t = np.linspace(0.0, 2 * np.pi, m.num_frames)
    for joint, centre, side in (("left_hip", "pelvis", 1), ("right_hip", "pelvis", -1),
                                ("left_collar", "spine3", 1), ("right_collar", "spine3", -1)):
        a = np.radians(degrees) * np.sin(t) * side
        j, c = T2M.index(joint), T2M.index(centre)
        v = pos[:, j] - pos[:, c]
        rotated = np.stack((np.cos(a) * v[:, 0] - np.sin(a) * v[:, 1],
                            np.sin(a) * v[:, 0] + np.cos(a) * v[:, 1], v[:, 2]), -1)  # about Z
        delta = rotated - v
        for k in [j, *_descendants(j)]:
            pos[:, k] += delta
    return replace(m, positions=pos.astype(np.float32))


def _descendants(j: int) -> list[int]:
    out = []
    for k in range(j + 1, T2M.num_joints):
        if T2M.parents[k] == j or T2M.parents[k] in out:
            out.append(k)
    return out


def test_realise_makes_drifting_joints_exportable_exactly(tmp_path):
    m = _drifting(walk(seconds=2.0, turn_deg=45.0))
    assert fit(m).position_error_m.max() > 0.005  # the rig cannot follow the raw joints
    r = realise_joints(m.positions)
    assert 0.005 < r.moved_m.max() < 0.1
    real = replace(m, positions=r.positions)
    assert fit(real).position_error_m.max() <= EXACT_M
    assert_exact(real, tmp_path, "realised")
    # a motion a rig already reproduces is left as it is
    w = walk(seconds=2.0)
    assert np.abs(realise(w.positions) - w.positions).max() < 1e-5


def _cli(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_cli_refuses_non_rigid_motion_unless_allowed(tmp_path, capsys):
    raw = _drifting(walk(seconds=2.0)).save(tmp_path / "raw.npz")
    assert _cli(["export", str(raw), str(tmp_path / "r.bvh")]) == 2
    err = capsys.readouterr().err
    assert "rig cannot follow" in err and "left_hip" in err and "--allow-error" in err and "mm" in err
    assert not (tmp_path / "r.bvh").exists()
    assert _cli(["export", str(raw), str(tmp_path / "r.bvh"), "--allow-error", "100"]) == 0
    assert (tmp_path / "r.bvh").is_file()


def test_cli_prints_real_units_and_importer_settings(tmp_path, capsys):
    src = walk(seconds=2.0).save(tmp_path / "w.npz")
    outs = [str(tmp_path / n) for n in ("w.glb", "w.usda", "w.bvh")]
    assert _cli(["export", str(src), *outs, "--target", "unreal"]) == 0
    lines = capsys.readouterr().out.splitlines()
    glb = next(ln for ln in lines if ln.startswith(outs[0]))
    assert "m, Y up" in glb and "@ 30 fps" in glb
    assert "cm, Z up" in next(ln for ln in lines if ln.startswith(outs[1]))
    assert _cli(["export", str(src), outs[2], "--target", "blender"]) == 0
    text = capsys.readouterr().out
    assert "Update Scene FPS" in text and "@ 24 fps" in text


def test_exact_frame_rates(tmp_path):
    assert exact_fps(1 / 0.0333333) == 30.0 and exact_fps(1 / 0.0416667) == 24.0
    assert exact_fps(30000 / 1001) == 30000 / 1001 and exact_fps(17.3) == 17.3
    m = replace(walk(seconds=2.0, fps=30.0), fps=1 / 0.0333333)
    text = export(m, tmp_path / "w.bvh").read_text()
    assert "Frame Time: 0.0333333333" in text
    pytest.importorskip("pxr")
    from pxr import Usd

    stage = Usd.Stage.Open(str(export(m, tmp_path / "w.usda")))
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, m.num_frames - 1.0)
    glb = read_gltf_positions(export(m, tmp_path / "w.glb"))
    assert np.allclose(glb.times, np.arange(m.num_frames) / 30.0, atol=1e-7)


def test_export_process_does_not_import_torch(tmp_path):
    src = walk(seconds=2.0).save(tmp_path / "w.npz")
    code = (
        "import sys; from pgr2m.cli import main; "
        f"rc = main(['export', {str(src)!r}, {str(tmp_path / 'w.bvh')!r}, {str(tmp_path / 'w.glb')!r}]); "
        "assert rc == 0, rc; assert 'torch' not in sys.modules, 'export imported torch'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, timeout=120)


@pytest.mark.shared
def test_real_bandai_namco_walk_exports_exactly(tmp_path):
    """A real Bandai Namco walk (root at the origin, Hips travelling 4 m, 30 fps, cm) in every format."""
    from conftest import shared_path

    archive = shared_path("data", "bandai-namco", "bandai-namco-1.tar.xz")
    with tarfile.open(archive) as tar:
        member = next(x for x in tar if x.name.endswith("dataset-1_walk_normal_001.bvh"))
        (tmp_path / "walk.bvh").write_bytes(tar.extractfile(member).read())
    m = load_motion(tmp_path / "walk.bvh")
    assert np.ptp(m.positions[:, m.joint_names.index("Hips"), 2]) > 2.0  # the hips really travel
    assert fit(m).position_error_m.max() <= EXACT_M
    assert prepare(m).fps == 30.0
    assert_exact(m, tmp_path, "bn")


def test_mannequin_has_a_torso_a_nose_and_soles_on_the_floor(tmp_path):
    from pgr2m.exporters.rig import mannequin_for

    rig = prepare(walk(seconds=2.0))
    mesh = mannequin_for(rig)
    rest = rig.rest_world_positions()
    v = mesh.vertices.astype(np.float64)
    assert abs(v[:, 1].min() - rest[:, 1].min()) < 1e-6, "soles on the floor, not under it"
    spine = T2M.index("spine2")
    near = v[np.abs(v[:, 1] - rest[spine, 1]) < 0.02]
    assert np.ptp(near[:, 2]) > 0.15, "the torso has depth"
    head = T2M.index("head")
    on_head = mesh.joint_indices[:, 0] == head
    assert v[on_head, 2].max() - rest[head, 2] > 0.1, "a nose on the front (+Z, where the feet point)"
    # a mocap root left at the origin gets no pole up to the travelling hips
    path = tmp_path / "origin.bvh"
    path.write_text(bandai_namco_bvh(walk(seconds=1.0, fps=30.0).positions, root="origin"))
    m2 = mannequin_for(prepare(load_motion(path)))
    assert not ((m2.joint_indices == 0) & (m2.joint_weights > 0)).any(), "nothing follows joint_Root"


def test_cli_solves_the_ik_once_for_several_outputs(tmp_path, monkeypatch, capsys):
    import pgr2m.exporters.rig as rig_module

    calls = []
    real = rig_module.solve_ik
    monkeypatch.setattr(rig_module, "solve_ik", lambda *a, **k: calls.append(1) or real(*a, **k))
    src = walk(seconds=2.0).save(tmp_path / "w.npz")
    outs = [str(tmp_path / n) for n in ("a.usda", "a.bvh", "a.glb")]
    assert _cli(["export", str(src), *outs, "--target", "blender"]) == 0
    assert len(calls) == 1
    assert all(Path(o).is_file() for o in outs)


def test_an_unmapped_naming_is_said_once(tmp_path, caplog, monkeypatch):
    # the CLI builds the rig for its report and again to write: the warning came twice
    import pgr2m.exporters.rig as rig_module

    monkeypatch.setattr(rig_module, "_UNMAPPED_SAID", set(), raising=False)   # not said by an earlier test
    path = tmp_path / "bn2.bvh"
    path.write_text(bandai_namco_bvh(walk(seconds=1.1, fps=30.0).positions, root="origin"))
    with caplog.at_level("WARNING", logger="pgr2m.exporters.rig"):
        assert _cli(["export", str(path), str(tmp_path / "a.bvh"), str(tmp_path / "a.glb"), "--target",
                     "unity"]) == 0
    assert sum("naming 'humanik' has no mapping" in r.getMessage() for r in caplog.records) == 1


def test_each_application_s_importer_line_follows_its_table():
    # docs/exporters.md's per-application table: the line the CLI prints says the same (every target but Blender
    # printed "set the scene to N fps", also for a format the application cannot import)
    from pgr2m.exporters.presets import importer_settings

    def line(target, fmt, units="cm", up="Y", fps=30.0):
        return importer_settings(target, fmt, units, up, fps, 90)

    assert "Maya has no built-in glTF importer" in line("maya", "glb", "m")
    assert "Maya has no built-in BVH importer" in line("maya", "bvh")
    assert "Time to 30 fps and the working units to centimetres" in line("maya", "fbx")
    assert "Unreal has no built-in BVH importer" in line("unreal", "bvh", up="Z")
    assert "Skeletal Mesh" in line("unreal", "fbx", up="Z") and "'root'" in line("unreal", "fbx", up="Z")
    assert "Humanoid" in line("unity", "fbx", "m") and "glTF package" in line("unity", "glb", "m")
    assert "nothing to set" in line("omniverse", "usd")
    assert "USD Character Import" in line("houdini", "usd", "m", fps=24.0) and "24 fps" in line("houdini", "usd", "m", fps=24.0)
    assert line(None, "bvh", "m").startswith("Any tool: the file is metres, Y up, 30 fps, frames 0–89")


@pytest.mark.parametrize("units", ["m", "cm"])
def test_a_z_up_bvh_reads_back_standing(tmp_path, units):
    # pgr2m's own `--up-axis Z` BVH (Unreal's, Houdini's) read back by every command: it was taken as Y up, the
    # figure lying on its back (6.2 m off the motion it was written from); now turned to Y up and said so
    from pgr2m.data.motion_io import load_motion

    src = walk(seconds=2.0, turn_deg=60.0)
    path = export(src, tmp_path / "zup.bvh", up_axis="Z", units=units)
    back = load_motion(path)
    names = list(back.joint_names)
    idx = [names.index(n) for n in src.joint_names]
    assert back.metadata["source_up_axis"] == "Z"
    assert np.abs(back.positions[:, idx] - src.positions).max() < 1e-5
    y_up = load_motion(export(src, tmp_path / "yup.bvh"))
    assert "source_up_axis" not in y_up.metadata


def test_a_take_written_back_on_its_own_bvh_keeps_the_file_s_channels(tmp_path):
    """A take back on its own skeleton (``pgr2m cleanup take.bvh``, ``pgr2m edit take.bvh``) is written with the
    file's channel layout: position channels on every joint that has them there (the Bandai Namco files: all),
    the rotation channels in the file's own order, and the same joints where they were."""
    from pgr2m.character.writers import write_on_own_file
    from pgr2m.data.bvh import read_bvh

    text = bandai_namco_bvh(walk(seconds=1.0).positions.astype(np.float64), root="origin")
    src = tmp_path / "take.bvh"
    src.write_text(text.replace("Zrotation Xrotation Yrotation", "Yrotation Xrotation Zrotation"))
    out = write_on_own_file(load_motion(src), src, tmp_path / "back.bvh")
    a, b = read_bvh(src), read_bvh(out)
    assert [j.channels for j in b.joints] == [j.channels for j in a.joints]
    assert all(j.channels[:3] == ("Xposition", "Yposition", "Zposition") for j in b.joints)
    np.testing.assert_allclose(b.world_positions(), a.world_positions(), atol=1e-3)    # cm
