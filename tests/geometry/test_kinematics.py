"""The two array back-ends of the geometry (torch for the model and data pipeline, NumPy for the torch-free
export path) agree: forward kinematics, sign continuity, quaternion → matrix; plus the parent-table helpers."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pgr2m.geometry import rotations as rt
from pgr2m.geometry import rotations_np as rn
from pgr2m.geometry.kinematics import forward_kinematics
from pgr2m.geometry.kinematics_np import children, forward_kinematics_np, rest_positions
from pgr2m.geometry.skeleton import KIT, T2M

TOL = 1e-12


def _random_quats(shape, seed):
    q = Rotation.random(int(np.prod(shape)), random_state=seed).as_quat()  # (x, y, z, w)
    return np.roll(q, 1, axis=-1).reshape(*shape, 4)


@pytest.mark.parametrize("skel", [T2M, KIT], ids=["t2m", "kit"])
def test_forward_kinematics_torch_equals_numpy(skel):
    t, j = 7, skel.num_joints
    local = _random_quats((t, j), 0)
    root = np.random.default_rng(1).normal(size=(t, 3))
    offsets = skel.canonical_offsets(torch.float64).numpy()
    ref = forward_kinematics(torch.from_numpy(local), torch.from_numpy(root), torch.from_numpy(offsets), skel.parents)
    trans = np.broadcast_to(offsets, (t, j, 3)).copy()
    trans[:, 0] = root
    pos, rot = forward_kinematics_np(local, trans, skel.parents)
    np.testing.assert_allclose(pos, ref.positions.numpy(), atol=TOL)
    np.testing.assert_allclose(rot, ref.world_rotations.numpy(), atol=TOL)
    # and a joint's world rotation is the product of the chain's local rotations (SciPy as the oracle)
    k = skel.num_joints - 1
    chain = [k]
    while skel.parents[chain[-1]] >= 0:
        chain.append(skel.parents[chain[-1]])
    want = Rotation.identity(t)
    for c in reversed(chain):
        want = want * Rotation.from_quat(np.roll(local[:, c], -1, axis=-1))
    np.testing.assert_allclose(np.abs((np.roll(want.as_quat(), 1, -1) * rot[:, k]).sum(-1)), 1.0, atol=1e-12)


def test_rest_pose_is_forward_kinematics_of_identity():
    offsets = T2M.canonical_offsets(torch.float64).numpy()
    offsets[0] = (0.1, 0.9, -0.2)  # the root at its own offset
    ident = np.zeros((1, T2M.num_joints, 4))
    ident[..., 0] = 1.0
    pos, _ = forward_kinematics_np(ident, offsets[None], T2M.parents)
    np.testing.assert_allclose(rest_positions(offsets, T2M.parents), pos[0], atol=TOL)
    assert np.allclose(rest_positions(offsets, T2M.parents)[0], offsets[0])


def test_children_lists_every_child_once():
    kids = children(T2M.parents)
    assert kids[0] == [1, 2, 3] and kids[9] == [12, 13, 14] and kids[10] == []
    assert sorted(c for ks in kids for c in ks) == list(range(1, T2M.num_joints))
    assert all(T2M.parents[c] == p for p, ks in enumerate(kids) for c in ks)
    assert children((-1, 0, -1, 2)) == [[1], [], [3], []]  # a second root is nobody's child


def test_sign_continuity_torch_equals_numpy():
    q = _random_quats((40, 3), 2)
    # a smooth path, then random sign flips
    q = rn.qslerp(np.broadcast_to(q[:1], q.shape), np.broadcast_to(q[1:2], q.shape),
                  np.broadcast_to(np.linspace(0, 1, 40)[:, None], (40, 3)))
    flips = np.where(np.random.default_rng(3).random((40, 3, 1)) < 0.5, -1.0, 1.0)
    noisy = q * flips
    got = rn.qfix(noisy, axis=0)
    np.testing.assert_array_equal(got, rt.qfix(torch.from_numpy(noisy), dim=0).numpy())
    assert ((got[1:] * got[:-1]).sum(-1) > 0).all()
    start = rn.qfix(noisy, axis=0, start_positive=True)
    assert (start[0, :, 0] >= 0).all() and ((start[1:] * start[:-1]).sum(-1) > 0).all()
    np.testing.assert_array_equal(np.abs(start), np.abs(got))
    # along another axis
    np.testing.assert_array_equal(rn.qfix(noisy.swapaxes(0, 1), axis=1), got.swapaxes(0, 1))


def test_quat_to_matrix_torch_equals_numpy_and_scipy():
    q = _random_quats((50,), 4) * 1.7  # not unit: both normalise
    m = rn.quat_to_matrix(q)
    np.testing.assert_allclose(m, rt.quat_to_matrix(torch.from_numpy(q)).numpy(), atol=TOL)
    np.testing.assert_allclose(m, Rotation.from_quat(np.roll(q, -1, -1)).as_matrix(), atol=TOL)
