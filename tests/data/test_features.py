"""HumanML3D features ↔ joints: the sample clip, round trips, contracts and bad input."""

import numpy as np
import pytest
import torch
from conftest import shared_path

from pgr2m.data.features import (
    feature_slices,
    features_to_joints,
    features_to_joints_torch,
    joints_to_features,
    rigid_bones,
)
from pgr2m.data.procedural import walk
from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import KIT, T2M


@pytest.fixture(scope="module")
def sample():
    root = shared_path("data", "humanml3d-sample")
    return np.load(root / "new_joint_vecs" / "012314.npy"), np.load(root / "new_joints" / "012314.npy")


def test_recover_reproduces_new_joints(sample):
    vecs, joints = sample
    assert np.abs(features_to_joints(vecs) - joints).max() <= 1e-5


def test_joints_features_joints_round_trip(sample):
    _, joints = sample
    feats = joints_to_features(joints)
    assert feats.shape == (joints.shape[0] - 1, 263) and feats.dtype == np.float32
    assert np.abs(features_to_joints(feats) - joints[:-1]).max() <= 1e-4


def test_features_match_released_slice_by_slice(sample):
    """Our features equal the released ones to ~1e-5 except near the clip end.

    The released clip was made from 171 raw frames (new_joints keeps 170); the heading is Gaussian-smoothed with
    σ = 20 frames in 'nearest' mode, so the last few dozen frames see a different edge. Away from the end every slice
    agrees; contacts agree everywhere.
    """
    vecs, joints = sample
    ours = joints_to_features(joints)
    ref = vecs[: len(ours)]
    for name, sl in feature_slices(22)._asdict().items():
        assert np.abs(ours[:100, sl] - ref[:100, sl]).max() < 2e-5, name
    assert np.array_equal(ours[:, feature_slices(22).contacts], ref[:, feature_slices(22).contacts])
    assert np.abs(ours - ref).max() < 0.02  # the edge effect is small


def test_procedural_round_trip_and_canonical_frame():
    m = walk(seconds=2.0, turn_deg=90.0)
    feats = joints_to_features(m.positions)
    rec = features_to_joints(feats)
    assert rec[..., 1].min() == pytest.approx(0.0, abs=1e-6)  # floor
    assert np.abs(rec[0, 0, [0, 2]]).max() < 1e-6  # root at the origin
    # faces +Z at frame 0: the left hip is on +X
    assert rec[0, 1, 0] > rec[0, 2, 0]
    # bone lengths are the canonical ones
    par = T2M.parents
    lengths = np.linalg.norm(rec[:, 1:] - rec[:, list(par[1:])], axis=-1)
    assert np.allclose(lengths, np.array(T2M.bone_lengths_m[1:])[None], atol=1e-5)


def test_features_are_translation_and_yaw_invariant():
    m = walk(seconds=2.0)
    pos = torch.from_numpy(m.positions).double()
    ang = torch.tensor(1.1, dtype=torch.float64)
    rot = torch.tensor([[torch.cos(ang), 0, torch.sin(ang)], [0, 1, 0], [-torch.sin(ang), 0, torch.cos(ang)]],
                       dtype=torch.float64)
    moved = pos @ rot.T + torch.tensor([3.0, 0.5, -2.0], dtype=torch.float64)
    a = joints_to_features(pos)
    b = joints_to_features(moved)
    assert np.abs(a - b).max() < 1e-4


def test_torch_recovery_is_batched_and_differentiable():
    feats = torch.from_numpy(joints_to_features(walk(seconds=1.0).positions)).double()
    batch = torch.stack((feats, feats.flip(0))).requires_grad_(True)
    out = features_to_joints_torch(batch)
    assert out.shape == (2, feats.shape[0], 22, 3)
    assert torch.allclose(out[0], features_to_joints_torch(feats))
    out.sum().backward()
    assert torch.isfinite(batch.grad).all()


def test_kit_width():
    assert KIT.feature_dim == 251 and T2M.feature_dim == 263
    assert feature_slices(21).contacts == slice(247, 251)


def test_bad_inputs():
    with pytest.raises(InputError, match=r"width 200"):
        features_to_joints(np.zeros((10, 200), np.float32))
    bad = np.zeros((10, 263), np.float32)
    bad[3, 5] = np.nan
    with pytest.raises(InputError, match="NaN"):
        features_to_joints(bad)
    with pytest.raises(InputError, match=r"\(T, J, 3\)"):
        joints_to_features(np.zeros((10, 22), np.float32))
    with pytest.raises(InputError, match="at least 2 frames"):
        joints_to_features(np.zeros((1, 22, 3), np.float32))


def test_rigid_bones_fixes_lengths_and_keeps_directions_and_root():
    m = walk(seconds=2.0, turn_deg=45.0)
    rec = features_to_joints(joints_to_features(m.positions))           # canonical lengths already
    assert np.abs(rigid_bones(rec) - rec).max() < 1e-5                 # a rigid skeleton is left alone
    par = list(T2M.parents[1:])
    rng = np.random.default_rng(0)
    stretched = rec.copy()
    for j in range(1, 22):                                              # stretch each bone per frame, in chain order
        p = T2M.parents[j]
        stretched[:, j] = stretched[:, p] + (rec[:, j] - rec[:, p]) * rng.uniform(0.8, 1.2, (len(rec), 1))
    fixed = rigid_bones(stretched)
    assert fixed.dtype == np.float32 and fixed.shape == rec.shape
    lengths = np.linalg.norm(fixed[:, 1:] - fixed[:, par], axis=-1)
    assert np.allclose(lengths, np.array(T2M.bone_lengths_m[1:])[None], atol=1e-5)
    assert np.abs(fixed[:, 0] - stretched[:, 0]).max() < 1e-6          # root path untouched
    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)
    cos = (unit(fixed[:, 1:] - fixed[:, par]) * unit(stretched[:, 1:] - stretched[:, par])).sum(-1)
    assert cos.min() > 1 - 1e-6                                         # every bone keeps its direction
