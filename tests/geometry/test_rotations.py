"""Contracts and invariants of the one rotations module."""

import math

import pytest
import torch

from pgr2m.geometry import rotations as R

torch.manual_seed(0)


def _rand_quats(n):
    return R.qnormalize(torch.randn(n, 4, dtype=torch.float64))


def test_quat_matrix_round_trip():
    q = _rand_quats(500)
    q = torch.where(q[:, :1] < 0, -q, q)
    assert torch.allclose(R.matrix_to_quat(R.quat_to_matrix(q)), q, atol=1e-10)


def test_qrot_matches_matrix():
    q = _rand_quats(100)
    v = torch.randn(100, 3, dtype=torch.float64)
    assert torch.allclose(R.qrot(q, v), (R.quat_to_matrix(q) @ v[..., None])[..., 0], atol=1e-12)


def test_qmul_is_composition():
    a, b = _rand_quats(50), _rand_quats(50)
    assert torch.allclose(R.quat_to_matrix(R.qmul(a, b)), R.quat_to_matrix(a) @ R.quat_to_matrix(b), atol=1e-12)


@pytest.mark.parametrize("order", R.EULER_ORDERS)
def test_euler_round_trip(order):
    ang = (torch.rand(300, 3, dtype=torch.float64) - 0.5) * torch.tensor([2 * math.pi, math.pi * 0.98, 2 * math.pi])
    m = R.euler_to_matrix(ang, order)
    back = R.euler_to_matrix(R.matrix_to_euler(m, order), order)
    assert torch.allclose(back, m, atol=1e-9)


@pytest.mark.parametrize("order", R.EULER_ORDERS)
def test_euler_gimbal_lock(order):
    ang = torch.tensor([[0.3, math.pi / 2, -0.4], [1.0, -math.pi / 2, 0.2]], dtype=torch.float64)
    m = R.euler_to_matrix(ang, order)
    assert torch.allclose(R.euler_to_matrix(R.matrix_to_euler(m, order), order), m, atol=1e-7)


def test_euler_order_meaning():
    # "ZXY" = Rz @ Rx @ Ry with angles[0] about Z
    ang = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    z = R.euler_to_matrix(torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64), "ZXY")
    x = R.euler_to_matrix(torch.tensor([0.0, 0.2, 0.0], dtype=torch.float64), "ZXY")
    y = R.euler_to_matrix(torch.tensor([0.0, 0.0, 0.3], dtype=torch.float64), "ZXY")
    assert torch.allclose(R.euler_to_matrix(ang, "ZXY"), z @ x @ y)
    # a positive rotation about Z takes +X towards +Y
    v = z @ torch.tensor([1.0, 0, 0], dtype=torch.float64)
    assert v[1] > 0


def test_unknown_order_is_rejected():
    from pgr2m.errors import InputError

    with pytest.raises(InputError, match="unknown Euler order 'XXY'; expected one of XYZ"):
        R.euler_to_matrix(torch.zeros(3), "XXY")


def test_qbetween_including_antiparallel():
    u = torch.randn(200, 3, dtype=torch.float64)
    v = torch.randn(200, 3, dtype=torch.float64)
    v[:10] = -u[:10] * 2.0
    q = R.qbetween(u, v)
    got = R.qrot(q, u / u.norm(dim=-1, keepdim=True))
    assert torch.allclose(got, v / v.norm(dim=-1, keepdim=True), atol=1e-9)


def test_cont6d_round_trip():
    q = _rand_quats(100)
    m = R.quat_to_matrix(q)
    assert torch.allclose(R.cont6d_to_matrix(R.quat_to_cont6d(q)), m, atol=1e-10)
    assert torch.allclose(R.quat_to_cont6d(q)[:, :3], m[:, :, 0])  # column 0 first


def test_qfix_and_slerp():
    q = _rand_quats(20)
    flipped = q * torch.where(torch.rand(20, 1) < 0.5, -1.0, 1.0).to(q)
    fixed = R.qfix(flipped)
    assert ((fixed[1:] * fixed[:-1]).sum(-1) >= 0).all()  # sign-continuous
    assert torch.allclose(R.quat_to_matrix(fixed), R.quat_to_matrix(q), atol=1e-12)
    a, b = _rand_quats(1), _rand_quats(1)
    assert torch.allclose(R.quat_to_matrix(R.qslerp(a, b, 0.0)), R.quat_to_matrix(a), atol=1e-9)
    assert torch.allclose(R.quat_to_matrix(R.qslerp(a, b, 1.0)), R.quat_to_matrix(b), atol=1e-9)
    mid = R.qslerp(a, b, 0.5)
    ang = lambda x, y: 2 * torch.acos((x * y).sum(-1).abs().clamp(max=1))  # noqa: E731
    assert torch.allclose(ang(a, mid), ang(mid, b), atol=1e-9)
