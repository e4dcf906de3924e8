"""The NumPy rotations (the torch-free export path) against their torch twins and SciPy, to round-off."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pgr2m.errors import InputError
from pgr2m.geometry import rotations as rt
from pgr2m.geometry import rotations_np as rn

TOL = 1e-12
RNG = np.random.default_rng(7)


def _quats(n, seed):
    return np.roll(Rotation.random(n, random_state=seed).as_quat(), 1, axis=-1)  # (w, x, y, z)


def _t(a):
    return torch.from_numpy(np.ascontiguousarray(a))


def test_products_inverse_rotation_and_normalise():
    a, b, v = _quats(64, 1), _quats(64, 2), RNG.normal(size=(64, 3))
    np.testing.assert_allclose(rn.qmul(a, b), rt.qmul(_t(a), _t(b)).numpy(), atol=TOL)
    np.testing.assert_allclose(rn.qinv(a), rt.qinv(_t(a)).numpy(), atol=TOL)
    np.testing.assert_allclose(rn.qrot(a, v), rt.qrot(_t(a), _t(v)).numpy(), atol=TOL)
    np.testing.assert_allclose(rn.qrot(a, v), Rotation.from_quat(np.roll(a, -1, -1)).apply(v), atol=TOL)
    np.testing.assert_allclose(rn.qnormalize(3 * a), rt.qnormalize(_t(3 * a)).numpy(), atol=TOL)
    np.testing.assert_allclose(rn.cross(v, v[::-1]), np.cross(v, v[::-1]), atol=TOL)


def test_between_including_antiparallel():
    u, v = RNG.normal(size=(32, 3)), RNG.normal(size=(32, 3))
    u[:3] = ((1, 0, 0), (0, 2, 0), (0.3, -0.2, 0.9))
    v[:3] = -u[:3]                                      # 180° turns: any perpendicular axis, pinned down here
    q = rn.qbetween(u, v)
    np.testing.assert_allclose(q, rt.qbetween(_t(u), _t(v)).numpy(), atol=1e-9)
    unit = v / np.linalg.norm(v, axis=-1, keepdims=True)
    np.testing.assert_allclose(rn.qrot(q, u / np.linalg.norm(u, axis=-1, keepdims=True)), unit, atol=1e-9)


def test_slerp_matrices_and_axis_angle():
    a, b, t = _quats(40, 3), _quats(40, 4), RNG.random(40)
    np.testing.assert_allclose(rn.qslerp(a, b, t), rt.qslerp(_t(a), _t(b), _t(t)).numpy(), atol=1e-10)
    m = rn.quat_to_matrix(a)
    np.testing.assert_allclose(m, rt.quat_to_matrix(_t(a)).numpy(), atol=TOL)
    np.testing.assert_allclose(rn.matrix_to_quat(m), rt.matrix_to_quat(_t(m)).numpy(), atol=TOL)
    axis, ang = RNG.normal(size=(40, 3)), RNG.uniform(-3, 3, 40)
    np.testing.assert_allclose(rn.axis_angle_to_quat(axis, ang), rt.axis_angle_to_quat(_t(axis), _t(ang)).numpy(),
                               atol=TOL)
    for ax in "XYZ":
        np.testing.assert_allclose(rn.axis_rotation_matrix(ax, ang), rt.axis_rotation_matrix(ax, _t(ang)).numpy(),
                                   atol=TOL)


@pytest.mark.parametrize("order", rn.EULER_ORDERS)
def test_matrix_to_euler_matches_torch_and_scipy(order):
    m = Rotation.random(50, random_state=5).as_matrix()
    got = rn.matrix_to_euler(m, order)
    np.testing.assert_allclose(got, rt.matrix_to_euler(_t(m), order).numpy(), atol=1e-10)
    np.testing.assert_allclose(Rotation.from_euler(order, got).as_matrix(), m, atol=1e-10)  # upper = intrinsic
    lock = rt.euler_to_matrix(torch.tensor([0.4, np.pi / 2, 0.0], dtype=torch.float64), order).numpy()
    np.testing.assert_allclose(rn.matrix_to_euler(lock, order), rt.matrix_to_euler(_t(lock), order).numpy(),
                               atol=1e-7)


def test_bad_euler_order_is_an_input_error():
    with pytest.raises(InputError, match="unknown Euler order 'XXY'"):
        rn.matrix_to_euler(np.eye(3), "XXY")
