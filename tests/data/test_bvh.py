"""The BVH reader: channel orders, position channels, End Sites, line endings, FK by hand, malformed files."""

import math

import numpy as np
import pytest
from conftest import shared_path

from pgr2m.data.bvh import BVHError, parse_bvh, read_bvh

ARM = """HIERARCHY
ROOT root
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
\tJOINT upper
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Xrotation Zrotation Yrotation
\t\tJOINT lower
\t\t{
\t\t\tOFFSET 2 0 0
\t\t\tCHANNELS 6 Zrotation Yrotation Xrotation Xposition Yposition Zposition
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.5 0 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0   0 0 0   0 0 0 2 0 0
1 2 3 90 0 0   0 90 0   0 0 0 2 0 0
"""


def test_fk_against_hand_computed_pose():
    clip = parse_bvh(ARM)
    assert clip.joint_names == ("root", "upper", "lower") and clip.parents == (-1, 0, 1)
    assert clip.fps == pytest.approx(25.0)
    assert clip.joints[0].rotation_order == "YXZ" and clip.joints[1].rotation_order == "XZY"
    p = clip.world_positions(include_end_sites=True)
    # frame 0: rest pose along +X; the end site 0.5 past 'lower'
    assert np.allclose(p[0], [[0, 0, 0], [1, 0, 0], [3, 0, 0], [3.5, 0, 0]])
    # frame 1: root at (1,2,3) turned 90° about Y (x → -z); 'upper' turns 90° about Z (x → y)
    # upper = root + Ry(90)·(1,0,0) = (1,2,2); lower = upper + Ry(90)·Rz(90)·(2,0,0) = upper + (0,2,0)
    assert np.allclose(p[1, 0], [1, 2, 3], atol=1e-9)
    assert np.allclose(p[1, 1], [1, 2, 2], atol=1e-9)
    assert np.allclose(p[1, 2], [1, 4, 2], atol=1e-9)
    assert np.allclose(p[1, 3], [1, 4.5, 2], atol=1e-9)


def test_crlf_tabs_and_blank_lines_parse_the_same():
    messy = ARM.replace("\n", "\r\n").replace("MOTION", "\r\nMOTION\r\n")
    assert np.array_equal(parse_bvh(messy).values, parse_bvh(ARM).values)


def test_channel_order_matters():
    a = parse_bvh(ARM)
    swapped = ARM.replace("CHANNELS 3 Xrotation Zrotation Yrotation", "CHANNELS 3 Zrotation Xrotation Yrotation")
    # frame 1 values (0, 90, 0) now mean X = 90 instead of Z = 90
    b = parse_bvh(swapped)
    assert not np.allclose(a.world_positions()[1], b.world_positions()[1])
    pb = b.world_positions()[1]
    # Ry(90) · Rx(90) · (2,0,0): Rx leaves x alone → lower = upper + Ry(90)·(2,0,0) = upper + (0,0,-2)
    assert np.allclose(pb[2] - pb[1], [0, 0, -2], atol=1e-9)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s.replace("HIERARCHY", "HIERARCH"), r"<bvh>:1: expected HIERARCHY"),
        (lambda s: s.replace("OFFSET 1 0 0", "OFFSET 1 0"), r"<bvh>:8: expected 3 numbers for OFFSET"),
        (lambda s: s.replace("Zrotation Yrotation", "Wrotation Yrotation"), r"unknown channel 'Wrotation'"),
        (lambda s: s.replace("CHANNELS 3 Xrotation", "CHANNELS 4 Xrotation"), r"count followed by that many"),
        (lambda s: s.replace("Frames: 2", "Frames: 3"), r"only 2 frame lines"),
        (lambda s: s.replace("1 2 3 90 0 0", "1 2 x 90 0 0"), r"<bvh>:25: frame line has a non-number 'x'"),
        (lambda s: s.replace("0 0 0 0 0 0   0 0 0", "0 0 0 0 0 0   0 0"), r"<bvh>:24: frame line has 14 values"),
        (lambda s: s.replace("Frame Time: 0.04", "Frame Time: 0"), r"Frame Time 0 is out of range"),
        (lambda s: s.split("MOTION")[0], r"unexpected end of file; expected MOTION"),
        (lambda s: s.replace("JOINT lower", "JOINT upper"), r"'upper' is used twice"),
    ],
)
def test_malformed_files_name_the_line(edit, message):
    with pytest.raises(BVHError, match=message):
        parse_bvh(edit(ARM))


def test_read_bvh_names_the_file(tmp_path):
    f = tmp_path / "broken.bvh"
    f.write_text(ARM.replace("OFFSET 2 0 0", "OFFSET two 0 0"))
    with pytest.raises(BVHError, match=r"broken\.bvh:12:"):
        read_bvh(f)


def test_to_motion_guesses_centimetres():
    text = ARM.replace("OFFSET 1 0 0", "OFFSET 0 100 0").replace("OFFSET 2 0 0", "OFFSET 0 80 0")
    m = parse_bvh(text).to_motion()  # 100 units tall → centimetres
    assert m.positions[0, 1, 1] == pytest.approx(1.0)
    assert m.positions[0, 2, 0] == pytest.approx(0.02)  # 'lower' takes its position channels (2, 0, 0)


def test_bandai_namco_file_matches_bvhio():
    bvhio = pytest.importorskip("bvhio")
    import tarfile

    arch = shared_path("data", "bandai-namco", "bandai-namco-1.tar.xz")
    with tarfile.open(arch) as tar:
        member = next(m for m in tar if m.name.endswith(".bvh"))
        text = tar.extractfile(member).read().decode()
    clip = parse_bvh(text, member.name)
    ours = clip.world_positions()
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "clip.bvh"
        p.write_text(text)
        root = bvhio.readAsHierarchy(str(p))
        joints = {j.Name: j for j, _, _ in root.layout()}
        for frame in (0, clip.num_frames // 2, clip.num_frames - 1):
            root.loadPose(frame)
            for i, name in enumerate(clip.joint_names):
                assert np.allclose(list(joints[name].PositionWorld), ours[frame, i], atol=1e-3)
    assert math.isclose(clip.fps, 30.0, rel_tol=1e-4)


@pytest.mark.parametrize("written, fps", [("0.0333333", 30.0), ("0.016667", 60.0), ("0.0416667", 24.0),
                                          ("0.0333333333", 30.0), ("0.04", 25.0), ("0.03", 1 / 0.03),
                                          ("0.0347", 1 / 0.0347)])
def test_a_frame_time_rounded_from_1_over_n_is_n_fps_exactly(written, fps):
    # Bandai Namco's 0.0333333 read as 30.00003 fps put an FBX's keys off whole frames in Blender; a value with
    # too few digits to tell (0.03) or that is no such rounding (0.0347) is kept as written
    lines = ARM.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frame Time"))
    lines[k] = f"Frame Time: {written}"
    assert parse_bvh("\n".join(lines) + "\n").fps == fps
