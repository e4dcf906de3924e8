"""BVH export, read back by an independent reader (bvhio), by our own BVH reader and by structural checks.

The round trips run through both readers, so without bvhio (a dev extra) only its half skips."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
from motion_cases import CASES

from pgr2m.data.bvh import read_bvh
from pgr2m.errors import InputError
from pgr2m.exporters import export, prepare, to_bvh
from pgr2m.exporters.bvh_writer import euler_curves


def bvhio_positions(path, names, frames=None):
    """World positions (T, J, 3) of the named joints at each frame, computed by bvhio."""
    bvhio = pytest.importorskip("bvhio", reason="this round trip needs bvhio (pip install 'pgr2m[dev]')")
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, *_ in root.layout()}
    n = len(root.Keyframes) if frames is None else frames
    out = np.empty((n, len(names), 3))
    for f in range(n):
        root.loadPose(f)
        out[f] = [list(joints[name].PositionWorld) for name in names]
    return out


def pgr2m_positions(path, names):
    """World positions (T, J, 3) of the named joints at each frame, by pgr2m's own BVH reader (file units)."""
    clip = read_bvh(path)
    return clip.world_positions()[:, [clip.joint_names.index(n) for n in names]]


READERS = {"bvhio": bvhio_positions, "pgr2m": pgr2m_positions}


@pytest.mark.parametrize("reader", sorted(READERS))
@pytest.mark.parametrize("name", sorted(CASES))
def test_world_positions_read_back_within_10um(tmp_path, name, reader):
    m = CASES[name]
    path = export(m, tmp_path / f"{name}.bvh")
    got = READERS[reader](path, m.joint_names)
    assert got.shape == m.positions.shape
    assert np.abs(got - m.positions).max() < 1e-5


@pytest.mark.parametrize("reader", sorted(READERS))
@pytest.mark.parametrize("order", ["XYZ", "YXZ", "ZYX"])
def test_rotation_orders_and_centimetres(tmp_path, order, reader):
    m = CASES["wave"]
    path = export(m, tmp_path / "w.bvh", rotation_order=order, units="cm")
    text = path.read_text()
    assert f"CHANNELS 3 {order[0]}rotation {order[1]}rotation {order[2]}rotation" in text
    got = READERS[reader](path, m.joint_names)
    assert np.abs(got / 100.0 - m.positions).max() < 1e-5


@pytest.mark.parametrize("reader", sorted(READERS))
def test_resampled_and_rest_frame_match_the_rig(tmp_path, reader):
    m = CASES["walk"]
    rig = prepare(m, fps=30, rest_frame=True, naming="humanik")
    path = export(m, tmp_path / "w30.bvh", fps=30, rest_frame=True, naming="humanik")
    text = path.read_text()
    assert f"Frames: {rig.num_frames}" in text and "Frame Time: 0.03333333" in text
    assert "ROOT Hips" in text and "JOINT LeftUpLeg" in text
    got = READERS[reader](path, rig.joint_names)
    assert np.abs(got - rig.world_positions()).max() < 1e-5
    assert np.allclose(got[0], rig.rest_world_positions(), atol=1e-5)


def test_structure(tmp_path):
    m = CASES["walk"]
    text = to_bvh(m)
    header, motion = text.split("MOTION\n")
    assert header.count("CHANNELS 6") == 1, "position channels on the root only"
    assert header.count("CHANNELS 3") == 21
    assert header.count("End Site") == 5  # head, two wrists, two feet
    assert header.count("{") == header.count("}")
    rows = motion.strip().splitlines()[2:]
    assert len(rows) == m.num_frames
    assert all(len(r.split()) == 6 + 3 * 21 for r in rows)
    assert not re.search(r"-0\.000000\b", motion)
    assert to_bvh(m) == text, "deterministic"


def test_euler_curves_are_unwrapped():
    """A joint spinning 3 full turns about Y gives a monotone angle, no 360° jumps."""
    t = np.linspace(0, 6 * np.pi, 200)
    q = np.zeros((200, 1, 4))
    q[:, 0, 0] = np.cos(t / 2)
    q[:, 0, 2] = np.sin(t / 2)
    for order in ("ZXY", "XYZ", "YZX"):
        e = euler_curves(q, order)
        steps = np.abs(np.diff(e, axis=0)).max()
        assert steps < 0.2
        total = e[-1, 0, order.index("Y")] - e[0, 0, order.index("Y")]
        assert total == pytest.approx(6 * np.pi, abs=1e-6)


def test_export_errors(tmp_path):
    m = CASES["walk"]
    with pytest.raises(InputError, match=r"unknown export format '\.obj'.*\.bvh.*\.usda.*\.glb"):
        export(m, tmp_path / "x.obj")
    with pytest.raises(InputError, match="too short"):
        export(m.frames(0, 1), tmp_path / "x.bvh")
    with pytest.raises(InputError, match="Motion"):
        export(m.positions, tmp_path / "x.bvh")
    nan = replace(m, positions=m.positions.copy())
    nan.positions[5, 7, 0] = np.nan  # arrays stay writable: the exporter checks again
    for suffix in (".bvh", ".usda", ".glb"):
        with pytest.raises(InputError, match="NaN"):
            export(nan, tmp_path / f"x{suffix}")
    flat = m.positions.copy()
    flat[:, 16] = flat[:, 13]  # shoulder on the collar
    with pytest.raises(InputError, match="zero-length bone left_collar→left_shoulder"):
        export(replace(m, positions=flat), tmp_path / "x.glb")
    with pytest.raises(InputError, match="unknown export option"):
        export(m, tmp_path / "x.bvh", colour="red")
    assert not list(tmp_path.iterdir()), "failed exports leave no file behind"


def test_joint_names_with_blanks_are_written_so_readers_keep_them_apart(tmp_path):
    """3ds Max Biped names ("Bip01 L Thigh") written as they were: bvhio read all 59 joints of such a file as
    "Bip01" (an audit). Blanks become '_' (a name that then collides gets a number)."""
    import bvhio

    from pgr2m.data.procedural import walk
    from pgr2m.exporters.bvh_writer import bvh_names
    from pgr2m.motion import Motion

    assert bvh_names(["Bip01", "Bip01 L Thigh", "Bip01_L_Thigh", "a\tb"]) == ["Bip01", "Bip01_L_Thigh",
                                                                              "Bip01_L_Thigh_2", "a_b"]
    m = walk(seconds=0.5)
    spaced = Motion(tuple(f"Bip01 {n}" for n in m.joint_names), m.parents, m.positions, m.fps)
    out = tmp_path / "biped.bvh"
    export(spaced, out)
    names = [j.Name for j, _, _ in bvhio.readAsHierarchy(str(out)).layout()]
    assert len(set(names)) == len(names) == 22 and names[0] == "Bip01_pelvis"


def test_a_one_joint_motion_exports_or_says_why_not(tmp_path, capsys):
    """A 1-joint BVH to .glb was an internal error from the mannequin (an audit): one clear line saying what to
    do; without the mannequin it exports."""
    from pgr2m.cli import main

    src = tmp_path / "one.bvh"
    src.write_text("HIERARCHY\nROOT Body\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation "
                   "Xrotation Yrotation\n End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 3\nFrame Time: "
                   "0.033333\n0 90 0 0 0 0\n0 91 0 0 0 0\n0 92 0 0 0 0\n")
    assert main(["export", str(src), str(tmp_path / "one.glb")]) == 2
    assert "no bone of non-zero length" in capsys.readouterr().err and not (tmp_path / "one.glb").exists()
    assert main(["export", str(src), str(tmp_path / "one.glb"), "--no-mannequin"]) == 0


def test_a_z_up_file_has_the_y_up_files_angles_in_the_order_about_its_own_axes():
    """Z up's default order is YXZ, Y up's ZXY about the new axes: each joint's curves are the Y-up file's
    (the turn about Y up becomes minus the turn about Z up's −Y). With ZXY about Z up a walk's collars neared
    the middle angle's 90° and Blender keyed them 34.6° apart in a frame (an audit)."""
    m = CASES["walk"]

    def angles(text):
        lines = text.split("MOTION")[1].strip().splitlines()[2:]
        return np.array([[float(x) for x in ln.split()] for ln in lines])

    y_up, z_up = to_bvh(m), to_bvh(m, up_axis="Z")
    assert "Zrotation Xrotation Yrotation" in y_up and "Yrotation Xrotation Zrotation" in z_up
    a, b = angles(y_up), angles(z_up)
    n = len(m.joint_names)
    ry, rz = a[:, 6:].reshape(len(a), n - 1, 3), b[:, 6:].reshape(len(b), n - 1, 3)   # after the root's 6
    np.testing.assert_allclose(rz, ry * np.array([-1.0, 1.0, 1.0]), atol=1e-3)
    assert "Zrotation Xrotation Yrotation" in to_bvh(m, up_axis="Z", rotation_order="ZXY")   # asked: kept
