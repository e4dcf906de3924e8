"""The conventions of pgr2m.geometry.rotations checked against an independent oracle, SciPy's Rotation.

SciPy stores quaternions scalar-last (x, y, z, w); upper-case Euler sequences are intrinsic, applied from the
parent frame inwards, so ``"ZXY"`` is R = Rz·Rx·Ry — the BVH reading our module documents."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from pgr2m.errors import InputError
from pgr2m.geometry import rotations as R

N = 64
TOL = 1e-10  # float64 throughout: agreement to round-off, not to a loose tolerance


@pytest.fixture(scope="module")
def rots():
    return Rotation.random(N, random_state=7)


def _ours(r: Rotation) -> torch.Tensor:
    xyzw = r.as_quat()
    return torch.from_numpy(np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1))  # → (w, x, y, z)


def _same_rotation(q: torch.Tensor, r: Rotation) -> None:
    ref = _ours(r).numpy()
    got = q.numpy()
    sign = np.sign(np.sum(ref * got, axis=1, keepdims=True))   # q and −q are one rotation
    np.testing.assert_allclose(got * sign, ref, atol=TOL)


def test_quaternion_to_matrix(rots):
    np.testing.assert_allclose(R.quat_to_matrix(_ours(rots)).numpy(), rots.as_matrix(), atol=TOL)


def test_matrix_to_quaternion(rots):
    _same_rotation(R.matrix_to_quat(torch.from_numpy(rots.as_matrix())), rots)


def test_product_rotation_and_inverse(rots):
    other = Rotation.random(N, random_state=8)
    _same_rotation(R.qmul(_ours(rots), _ours(other)), rots * other)
    _same_rotation(R.qinv(_ours(rots)), rots.inv())
    v = np.random.default_rng(0).normal(size=(N, 3))
    np.testing.assert_allclose(R.qrot(_ours(rots), torch.from_numpy(v)).numpy(), rots.apply(v), atol=TOL)


@pytest.mark.parametrize("order", R.EULER_ORDERS)
def test_euler_both_ways(rots, order):
    angles = rots.as_euler(order)                                     # radians, intrinsic
    m = R.euler_to_matrix(torch.from_numpy(angles), order).numpy()
    np.testing.assert_allclose(m, rots.as_matrix(), atol=TOL)
    back = R.matrix_to_euler(torch.from_numpy(rots.as_matrix()), order).numpy()
    np.testing.assert_allclose(Rotation.from_euler(order, back).as_matrix(), rots.as_matrix(), atol=1e-9)


def test_axis_angle_and_yaw():
    rv = np.random.default_rng(1).normal(size=(N, 3))
    angle = np.linalg.norm(rv, axis=1)
    q = R.axis_angle_to_quat(torch.from_numpy(rv), torch.from_numpy(angle))
    _same_rotation(q, Rotation.from_rotvec(rv))
    yaw = np.linspace(-3, 3, N)
    _same_rotation(R.yaw_quat(torch.from_numpy(yaw)), Rotation.from_euler("Y", yaw[:, None]))


def test_slerp(rots):
    a, b = rots[:N // 2], rots[N // 2:]
    t = 0.3
    ours = R.qslerp(_ours(a), _ours(b), t)
    for i in range(N // 2):
        pair = Rotation.concatenate([a[i], b[i]])
        ref = Slerp([0.0, 1.0], pair)([t])
        _same_rotation(ours[i: i + 1], ref)


def test_cont6d_is_the_first_two_matrix_columns(rots):
    d6 = R.quat_to_cont6d(_ours(rots)).numpy()
    m = rots.as_matrix()
    np.testing.assert_allclose(d6, np.concatenate([m[:, :, 0], m[:, :, 1]], axis=1), atol=TOL)
    np.testing.assert_allclose(R.cont6d_to_matrix(torch.from_numpy(d6)).numpy(), m, atol=TOL)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX", "ZXZ", "YX", "Z", ""])
def test_numpy_euler_to_quat_any_axes(order):
    """BVH channel orders: Tait–Bryan, proper Euler, fewer axes; intrinsic like SciPy's upper-case sequences."""
    from pgr2m.geometry import rotations_np as rn

    ang = np.random.default_rng(3).uniform(-np.pi, np.pi, size=(N, len(order)))
    q = torch.from_numpy(rn.euler_to_quat(ang, order))
    ref = Rotation.from_euler(order, ang) if order else Rotation.identity(N)
    _same_rotation(q, ref)
    with pytest.raises(InputError, match="do not match"):
        rn.euler_to_quat(ang, order + "W")
