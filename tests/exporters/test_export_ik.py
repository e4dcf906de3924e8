"""IK (rotations from positions), the rig, presets and the mannequin mesh of pgr2m.exporters.

The motion cases (procedural walk/wave/squat, plus a backwards-facing and a lying-down variant) come from
tests/motion_cases.py, shared with the other export tests.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from motion_cases import BACKWARDS, CASES, LYING, rotated

from pgr2m.errors import InputError
from pgr2m.exporters import prepare, resolve_options
from pgr2m.exporters.mannequin import mannequin_mesh
from pgr2m.exporters.presets import TARGETS
from pgr2m.exporters.rig import build_rig, expected_positions
from pgr2m.geometry.ik import solve_ik
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion


@pytest.mark.parametrize("name", sorted(CASES))
def test_fk_of_ik_reproduces_positions(name):
    m = CASES[name]
    r = solve_ik(m.positions, m.parents, m.joint_names)
    assert r.anatomical
    assert r.position_error_m.shape == (22,)
    assert r.position_error_m.max() < 1e-5  # float32 input precision
    q = r.local_rotations
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-9)
    assert ((q[1:] * q[:-1]).sum(-1) > 0.9).all(), (
        "local rotations must be continuous (no sign flips or jumps)"
    )


def test_ik_is_body_relative():
    """Facing backwards or lying down changes only the root rotation, not any joint's local rotation."""
    m = CASES["walk"]
    ref = solve_ik(m.positions, m.parents, m.joint_names)
    for r in (BACKWARDS, LYING):
        other = solve_ik(rotated(m, r).positions, m.parents, m.joint_names)
        dots = np.abs((ref.local_rotations[:, 1:] * other.local_rotations[:, 1:]).sum(-1))
        assert dots.min() > 1 - 1e-6
        assert np.allclose(ref.offsets, other.offsets, atol=1e-5)


def _turned_out_leg_motion() -> Motion:
    """Knees bending while the thighs are turned out by 35° about their own axis (and the arms swing)."""
    import torch

    from pgr2m.geometry.kinematics import forward_kinematics
    from pgr2m.geometry.rotations import axis_angle_to_quat, qmul

    t = 40
    s = torch.sin(torch.linspace(0, 2 * math.pi, t, dtype=torch.float64))
    x, y, z = (torch.eye(3, dtype=torch.float64)[i] for i in range(3))
    rot = lambda axis, a: axis_angle_to_quat(axis.expand(t, 3), a)  # noqa: E731
    q = torch.zeros(t, 22, 4, dtype=torch.float64)
    q[..., 0] = 1.0
    for hip, knee, sign in ((1, 4, 1.0), (2, 5, -1.0)):
        q[:, hip] = qmul(
            rot(y, torch.full((t,), sign * math.radians(35.0), dtype=torch.float64)), rot(x, -0.4 * s)
        )
        q[:, knee] = rot(x, 0.6 + 0.5 * s)
    for shoulder, elbow in ((16, 18), (17, 19)):
        q[:, shoulder] = qmul(
            rot(y, torch.full((t,), math.radians(50.0), dtype=torch.float64)), rot(x, 0.3 * s)
        )
        q[:, elbow] = rot(x, -0.8 - 0.4 * s)
    root = torch.zeros(t, 3, dtype=torch.float64)
    root[:, 1] = 1.0
    pos = forward_kinematics(q, root, T2M.canonical_offsets(), T2M.parents).positions
    return Motion.from_joints(pos.numpy().astype(np.float32))


def test_knees_and_elbows_bend_about_one_local_axis():
    """The thigh and upper-arm twist follows the limb's bend plane: knees flex about local X, elbows about Y."""
    m = _turned_out_leg_motion()
    r = solve_ik(m.positions, m.parents, m.joint_names)
    assert r.position_error_m.max() < 1e-5
    for joint, axis in (("left_knee", 0), ("right_knee", 0), ("left_elbow", 1), ("right_elbow", 1)):
        v = r.local_rotations[:, T2M.index(joint), 1:]
        unit = np.abs(v) / np.linalg.norm(v, axis=1, keepdims=True)
        assert unit[:, axis].min() > 0.99, joint
    q = r.local_rotations
    assert ((q[1:] * q[:-1]).sum(-1) > 0.97).all()


def test_torso_twist_is_shared_along_the_spine():
    """Shoulders turning 60° against the hips: spine1, spine2 and spine3 each twist by about a third."""
    import torch

    from pgr2m.geometry.kinematics import forward_kinematics
    from pgr2m.geometry.rotations import axis_angle_to_quat

    t = 30
    twist = torch.linspace(0, math.radians(60.0), t, dtype=torch.float64)
    q = torch.zeros(t, 22, 4, dtype=torch.float64)
    q[..., 0] = 1.0
    q[:, T2M.index("spine3")] = axis_angle_to_quat(
        torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(t, 3), twist
    )
    root = torch.zeros(t, 3, dtype=torch.float64)
    root[:, 1] = 1.0
    pos = forward_kinematics(q, root, T2M.canonical_offsets(), T2M.parents).positions.numpy()
    r = solve_ik(pos, T2M.parents, T2M.joint_names)
    assert r.position_error_m.max() < 1e-6
    for joint in ("spine1", "spine2", "spine3"):
        lq = r.local_rotations[:, T2M.index(joint)]
        got = 2 * np.arctan2(lq[:, 2], lq[:, 0])
        assert np.abs(got - twist.numpy() / 3).max() < math.radians(1.0), joint


def test_rest_pose_is_a_t_pose():
    m = CASES["walk"]
    r = solve_ik(m.positions, m.parents, m.joint_names)
    off = r.offsets
    for arm in ("left_shoulder", "left_elbow", "left_wrist"):
        d = off[T2M.index(arm)]
        assert d[0] > 0.99 * np.linalg.norm(d)  # left arm along +X
    for arm in ("right_shoulder", "right_elbow", "right_wrist"):
        d = off[T2M.index(arm)]
        assert -d[0] > 0.99 * np.linalg.norm(d)
    for leg in ("left_knee", "right_ankle"):
        d = off[T2M.index(leg)]
        assert -d[1] > 0.99 * np.linalg.norm(d)  # legs straight down
    # bone lengths are the clip's own
    lengths = np.linalg.norm(off, axis=1)
    assert np.allclose(lengths[1:], T2M.bone_lengths_m[1:], atol=1e-5)


def test_ik_handles_non_rigid_skeleton_with_bounded_error():
    """Bone lengths are constant in the rig (medians): a clip with stretching bones fits, error reported."""
    m = CASES["walk"]
    pos = m.positions.astype(np.float64).copy()
    rng = np.random.default_rng(0)
    pos += rng.normal(scale=0.002, size=pos.shape)
    r = solve_ik(pos, m.parents, m.joint_names)
    assert 0.0005 < r.position_error_m.max() < 0.05


def test_generic_skeleton_falls_back():
    """A non-T2M skeleton (a 4-joint chain with a fork) still gets an exact rig where the parents allow."""
    parents = (-1, 0, 1, 1)
    t = np.linspace(0, 1, 10)
    pos = np.zeros((10, 4, 3))
    pos[:, 1] = [0, 1, 0]
    pos[:, 2] = np.stack((np.sin(t), 1 + np.cos(t), 0 * t), -1)
    pos[:, 3] = np.stack((-np.cos(t), 1 + np.sin(t), 0 * t), -1)
    r = solve_ik(pos, parents, ("a", "b", "c", "d"))
    assert not r.anatomical
    assert r.position_error_m.max() < 1e-9


def test_kit_skeleton_round_trips():
    """KIT-ML's 21-joint skeleton (no anatomical table): FK of random rotations is fitted exactly."""
    import torch

    from pgr2m.geometry.kinematics import forward_kinematics
    from pgr2m.geometry.rotations import axis_angle_to_quat
    from pgr2m.geometry.skeleton import KIT

    g = torch.Generator().manual_seed(0)
    t = 30
    axis = torch.randn(KIT.num_joints, 3, generator=g, dtype=torch.float64)
    amount = torch.rand(KIT.num_joints, generator=g, dtype=torch.float64)
    ang = torch.linspace(0, 1, t, dtype=torch.float64)[:, None] * amount
    q = axis_angle_to_quat(axis.expand(t, -1, -1), ang)
    root = torch.zeros(t, 3, dtype=torch.float64)
    root[:, 2] = torch.linspace(0, 1, t, dtype=torch.float64)
    pos = forward_kinematics(q, root, KIT.canonical_offsets() * 0.2, KIT.parents).positions.numpy()
    m = Motion.from_joints(pos.astype(np.float32), fps=12.5, skeleton=KIT)
    rig = prepare(m)
    assert rig.ik_error_m.max() < 1e-5
    assert np.abs(rig.world_positions() - pos).max() < 1e-5


def test_ik_errors():
    m = CASES["walk"]
    with pytest.raises(InputError, match="too short"):
        solve_ik(m.positions[:1], m.parents, m.joint_names)
    bad = m.positions.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        solve_ik(bad, m.parents, m.joint_names)
    flat = m.positions.copy()
    flat[:, 4] = flat[:, 1]  # knee on the hip
    with pytest.raises(InputError, match="zero-length bone left_hip→left_knee"):
        solve_ik(flat, m.parents, m.joint_names)


@pytest.mark.parametrize("target", [None, *TARGETS])
def test_rig_world_positions_match_motion(target):
    """Every preset's rig, before resampling, reproduces the motion in its own units and axes."""
    m = CASES["walk"]
    opts = replace(resolve_options(target), fps=None, root_motion="hips")
    rig = build_rig(m, opts)
    want = expected_positions(m, opts)
    assert np.abs(rig.world_positions() - want).max() < 1e-5 * opts.scale


def test_root_motion_modes():
    m = CASES["walk"]
    hips = prepare(m).world_positions()
    ground = prepare(m, root_motion="ground")
    assert ground.joint_names[0] == "root" and ground.parents[1] == 0
    assert np.abs(ground.world_positions()[:, 1:] - hips).max() < 1e-5
    assert np.allclose(ground.translations[:, 0, 1], 0.0)  # the ground root stays on the floor
    inplace = prepare(m, root_motion="in_place").world_positions()
    assert np.allclose(inplace[:, 0, [0, 2]], 0.0)
    assert np.allclose(inplace[:, 0, 1], hips[:, 0, 1], atol=1e-6)


def test_resampling_keeps_duration_and_coincident_frames():
    m = CASES["walk"]  # 20 fps, 40 frames
    native = prepare(m).world_positions()
    rig = prepare(m, fps=60)
    assert rig.fps == 60.0
    # T frames last T / fps: 40 at 20 fps are 120 at 60 (the last two hold the last pose) and 48 at 24; the
    # source's frames are every third
    assert rig.num_frames == m.num_frames * 3
    assert np.abs(rig.world_positions()[::3] - native).max() < 1e-5
    assert np.abs(rig.world_positions()[-2:] - native[-1]).max() < 1e-5
    assert math.isclose(rig.times[-1] + 1 / 60, m.num_frames / m.fps)
    rig24 = prepare(m, fps=24)
    assert rig24.num_frames == 48


def test_rest_frame_and_z_up_and_units():
    m = CASES["walk"]
    rig = prepare(m, rest_frame=True, up_axis="Z", units="cm")
    assert rig.num_frames == m.num_frames + 1
    rest = rig.world_positions()[0]
    assert np.allclose(rest, rig.rest_world_positions(), atol=1e-6)
    assert rest[:, 2].min() == pytest.approx(0.0, abs=1e-4)  # feet on the floor, Z up
    assert 140 < np.ptp(rest[:, 2]) < 170  # ankle to head joint of a ~1.6 m figure, in centimetres
    assert (
        np.abs(
            rig.world_positions()[1:] - expected_positions(m, resolve_options(up_axis="Z", units="cm"))
        ).max()
        < 1e-3
    )


def test_presets_and_option_errors():
    assert resolve_options("maya").units == "cm"
    assert resolve_options("unreal").root_motion == "ground"
    assert resolve_options("maya", units="m").units == "m"
    with pytest.raises(InputError, match="unknown export target 'max'"):
        resolve_options("max")
    with pytest.raises(InputError, match="unknown export option"):
        resolve_options(None, colour="red")
    with pytest.raises(InputError, match="up_axis"):
        resolve_options(None, up_axis="X")
    with pytest.raises(InputError, match="rotation_order"):
        resolve_options(None, rotation_order="XXY")


def test_humanik_names():
    rig = prepare(CASES["walk"], naming="humanik")
    assert rig.joint_names[:3] == ("Hips", "LeftUpLeg", "RightUpLeg")
    assert prepare(CASES["walk"], naming="mixamo").joint_names[0] == "mixamorig:Hips"


def test_mannequin_mesh_is_closed_skinned_and_outward():
    rig = prepare(CASES["walk"])
    mesh = mannequin_mesh(rig.rest_world_positions(), rig.parents, segments=12, joint_names=rig.source_names)
    v, f = mesh.vertices.astype(np.float64), mesh.faces
    assert mesh.joint_indices.shape == mesh.joint_weights.shape == (len(v), 4)
    assert np.allclose(mesh.joint_weights.sum(1), 1.0, atol=1e-6)
    assert mesh.joint_indices.max() < 22 and f.max() < len(v)
    edges = np.sort(np.concatenate((f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]])), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all(), "every edge is shared by exactly two triangles (closed surfaces)"
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert (np.einsum("ij,ij->i", fn, mesh.normals[f].mean(1)) > 0).all()
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    coarse = mannequin_mesh(rig.rest_world_positions(), rig.parents, segments=6)
    assert len(coarse.faces) < len(f)
