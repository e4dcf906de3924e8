"""``pgr2m export``: formats by extension, presets, options and one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from motion_cases import CASES

from pgr2m.cli import main
from pgr2m.data.motion_io import load_motion
from pgr2m.exporters.presets import joint_display_names
from pgr2m.geometry.skeleton import T2M


def run(argv):
    """The exit status of ``pgr2m ARGV`` (argparse errors exit with SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.fixture()
def motion_file(tmp_path):
    return CASES["walk"].save(tmp_path / "walk.npz")


def test_export_several_formats(tmp_path, motion_file, capsys):
    outs = [tmp_path / n for n in ("w.bvh", "w.usda", "w.glb")]
    rc = run(["export", str(motion_file), *map(str, outs), "--target", "maya", "--fps", "native"])
    assert rc == 0
    printed = capsys.readouterr().out
    for o in outs:
        assert o.is_file() and str(o) in printed
    assert "cm, Y up" in printed and "max error" in printed and "Maya:" in printed
    # the BVH is read back by the project's own BVH reader via load_motion (centimetres → metres)
    back = load_motion(outs[0])
    assert back.num_frames == CASES["walk"].num_frames
    order = [back.joint_names.index(n) for n in joint_display_names(T2M.joint_names, "humanik")]
    assert np.abs(back.positions[:, order] - CASES["walk"].positions).max() < 1e-5


def test_joints_npy_input_and_options(tmp_path):
    npy = tmp_path / "joints.npy"
    np.save(npy, CASES["squat"].positions)
    out = tmp_path / "s.bvh"
    rc = run(
        [
            "export",
            str(npy),
            str(out),
            "--fps",
            "30",
            "--rotation-order",
            "XYZ",
            "--rest-frame",
            "--naming",
            "humanik",
        ]
    )
    assert rc == 0
    text = out.read_text()
    assert (
        "ROOT Hips" in text and "Xrotation Yrotation Zrotation" in text and "Frame Time: 0.03333333" in text
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["x.obj"], "unknown export format '.obj'"),
        (["x.bvh", "--fps", "fast"], "expected 'native' or a frame rate"),
        (["x.bvh", "--target", "max"], "invalid choice"),
        (["x.bvh", "--rotation-order", "XXZ"], "rotation_order must be one of"),
    ],
)
def test_errors_are_one_line(tmp_path, motion_file, capsys, argv, message):
    argv = [str(tmp_path / a) if a.startswith("x.") else a for a in argv]
    rc = run(["export", str(motion_file), *argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not any(p.name.startswith("x.") for p in tmp_path.iterdir())


def test_missing_motion(tmp_path, capsys):
    assert run(["export", str(tmp_path / "nope.npz"), str(tmp_path / "o.bvh")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_21_joint_array_is_named_as_read_as_kit(tmp_path, capsys):
    # a (T, 21, 3) array is KIT-ML's skeleton; a T2M array cut to 21 joints failed with "non-rigid bones" alone
    from pgr2m.cli import main
    from pgr2m.data.procedural import walk

    np.save(tmp_path / "w21.npy", walk(seconds=1.0).positions[:, :21])
    assert main(["export", str(tmp_path / "w21.npy"), str(tmp_path / "w21.bvh")]) == 2
    err = capsys.readouterr().err
    assert "read as KIT-ML's 21 joints" in err and "(T, 22, 3)" in err and not (tmp_path / "w21.bvh").exists()


def test_retarget_takes_every_root_motion_export_does(tmp_path, capsys):
    # retargeting.md's `--root-motion ground` (the unreal target's default) was refused by `retarget`'s choices
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.cli import main
    from pgr2m.data.bvh import read_bvh
    from pgr2m.data.procedural import walk

    take = tmp_path / "take.bvh"
    take.write_text(bandai_namco_bvh(walk(seconds=1.0).positions, fps=20, root="origin"))
    walk(seconds=1.0).save(tmp_path / "m.npz")
    assert main(["retarget", str(tmp_path / "m.npz"), "--to", str(take), "--out", str(tmp_path / "g.bvh"),
                 "--root-motion", "ground"]) == 0
    w = read_bvh(tmp_path / "g.bvh").world_positions()
    assert np.ptp(w[:, 0, 1]) < 1e-6 and np.abs(w[:, 1, [0, 2]] - w[:, 0, [0, 2]]).max() < 1e-6   # under the hips
    assert np.linalg.norm(w[-1, 0] - w[0, 0]) > 0.5                                               # and travels
