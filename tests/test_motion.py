"""The Motion record: validation, .npz round trip, motion_io dispatch."""

import numpy as np
import pytest

from pgr2m.data.features import joints_to_features
from pgr2m.data.motion_io import load_motion
from pgr2m.data.procedural import PROCEDURAL_CLIPS
from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion


def test_save_load_identical(tmp_path, walk_motion):
    m = walk_motion.with_metadata(seed=3, text="a person walks", model_id="abc")
    p = m.save(tmp_path / "m.npz")
    back = Motion.load(p)
    assert back.joint_names == m.joint_names and back.parents == m.parents
    assert np.array_equal(back.positions, m.positions) and back.fps == m.fps
    assert back.metadata == m.metadata
    assert p.read_bytes() == m.to_npz_bytes()  # deterministic bytes


def test_validation_errors():
    pos = np.zeros((5, 22, 3), np.float32)
    with pytest.raises(InputError, match="names"):
        Motion(T2M.joint_names[:21], T2M.parents, pos, 20.0)
    pos[2, 3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        Motion(T2M.joint_names, T2M.parents, pos, 20.0)
    with pytest.raises(InputError, match="fps"):
        Motion(T2M.joint_names, T2M.parents, np.zeros((5, 22, 3)), 0.0)
    bad_par = list(T2M.parents)
    bad_par[3] = 7
    with pytest.raises(InputError, match="parent"):
        Motion(T2M.joint_names, bad_par, np.zeros((5, 22, 3)), 20.0)


def test_procedural_clips_are_deterministic_and_grounded():
    for name, fn in PROCEDURAL_CLIPS.items():
        a, b = fn(), fn()
        assert np.array_equal(a.positions, b.positions), name
        assert a.positions[..., 1].min() == pytest.approx(0.0, abs=1e-6)
        lengths = np.linalg.norm(a.positions[:, 1:] - a.positions[:, list(T2M.parents[1:])], axis=-1)
        assert np.allclose(lengths, np.array(T2M.bone_lengths_m[1:]), atol=1e-5), name


def test_load_motion_dispatch(tmp_path, walk_motion):
    np.save(tmp_path / "j.npy", walk_motion.positions)
    np.save(tmp_path / "f.npy", joints_to_features(walk_motion.positions))
    walk_motion.save(tmp_path / "m.npz")
    assert load_motion(tmp_path / "j.npy").num_frames == walk_motion.num_frames
    assert load_motion(tmp_path / "f.npy").num_frames == walk_motion.num_frames - 1
    assert load_motion(tmp_path / "m.npz").num_frames == walk_motion.num_frames
    np.save(tmp_path / "bad.npy", np.zeros((10, 7)))
    with pytest.raises(InputError, match=r"\(T, 263\)"):
        load_motion(tmp_path / "bad.npy")
    with pytest.raises(InputError, match="no such file"):
        load_motion(tmp_path / "missing.npz")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(InputError, match="unknown motion file type"):
        load_motion(tmp_path / "x.txt")


@pytest.mark.parametrize("scale, says", [(100.0, r"; they look like centimetres \(divide by 100\)"),
                                         (1000.0, r"; they look like millimetres \(divide by 1000\)"), (0.05, "")])
def test_joints_npy_not_in_metres_is_refused(tmp_path, walk_motion, scale, says):
    # a (T, 22, 3) joints file in centimetres, read as metres, made a figure 140 m tall that every exporter wrote
    np.save(tmp_path / "j.npy", walk_motion.positions * np.float32(scale))
    with pytest.raises(InputError, match=rf"bones are .* × HumanML3D's.*\(T, 22, 3\) in metres{says}$"):
        load_motion(tmp_path / "j.npy")
    np.save(tmp_path / "child.npy", walk_motion.positions * np.float32(0.6))   # a child's size is metres still
    assert load_motion(tmp_path / "child.npy").num_frames == walk_motion.num_frames


def test_positions_at_fractional_frames_are_whole_frames_exactly_and_linear_between():
    from pgr2m.motion import frames_around, positions_at

    p = np.random.default_rng(0).normal(size=(5, 3, 3)).astype(np.float32)
    assert np.array_equal(positions_at(p, np.array([0.0, 2.0, 4.0])), p[[0, 2, 4]])
    got = positions_at(p, np.array([1.25]))
    assert np.allclose(got[0], 0.75 * p[1] + 0.25 * p[2], atol=1e-6) and got.dtype == p.dtype
    lo, hi, f = frames_around(np.array([-1.0, 3.5, 9.0]), 5)    # held at the ends, never extrapolated
    assert lo.tolist() == [0, 3, 4] and hi.tolist() == [1, 4, 4] and f.tolist() == [0.0, 0.5, 1.0]
    assert np.array_equal(positions_at(p, np.array([-1.0, 9.0])), p[[0, 4]])
