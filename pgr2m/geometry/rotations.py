"""Geometric conventions of pgr2m, stated once, and the batched torch conversions between them.

Conventions (every module of the project follows these; convert only at format boundaries):

* **Frame.** Right-handed, metres, **Y up**. A canonical (HumanML3D) body faces **+Z** and its left side is **+X**.
* **Quaternions** are ``(w, x, y, z)`` (scalar first, as HumanML3D), Hamilton product, unit length, acting on
  column vectors: ``v' = q v q*``. glTF and USD store ``(x, y, z, w)`` / ``GfQuatf(w, (x, y, z))``; the exporters
  convert at their boundary.
* **Rotation matrices** act on column vectors: ``v' = R @ v``. Composition ``R = R_parent @ R_local``.
* **Euler angles** are *intrinsic* and named by the order the axes are applied from the parent frame inwards, as BVH
  channel lists are: order ``"ZXY"`` means ``R = Rz(a0) @ Rx(a1) @ Ry(a2)`` with ``angles[..., 0]`` the Z angle.
  Angles are radians here; BVH degrees are converted by its reader and writer.
* **6D rotations** are the first two *columns* of the matrix, column 0 then column 1 (HumanML3D's ``cont6d``).

Shapes: ``(..., 4)`` quaternions, ``(..., 3, 3)`` matrices, ``(..., 3)`` vectors/Euler angles, ``(..., 6)`` 6D.

:mod:`pgr2m.geometry.rotations_np` has the same functions in NumPy float64 for the torch-free paths (export,
the rig); the two are tested against each other.
"""

from __future__ import annotations

import torch

from pgr2m.errors import InputError

__all__ = [
    "EULER_ORDERS",
    "qmul",
    "qinv",
    "qrot",
    "qnormalize",
    "qbetween",
    "qfix",
    "qslerp",
    "quat_to_matrix",
    "matrix_to_quat",
    "euler_to_matrix",
    "axis_rotation_matrix",
    "matrix_to_euler",
    "quat_to_cont6d",
    "cont6d_to_matrix",
    "axis_angle_to_quat",
    "yaw_quat",
]

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_EPS = 1e-12


def qnormalize(q: torch.Tensor) -> torch.Tensor:
    """Unit-normalise quaternions (..., 4)."""
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def qmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a ⊗ b of (..., 4) quaternions (broadcasting)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def qinv(q: torch.Tensor) -> torch.Tensor:
    """Inverse of unit quaternions (the conjugate)."""
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def _broadcast_shape(a: torch.Size, b: torch.Size) -> torch.Size:
    """Return the broadcast of two shapes (NumPy's rules), in plain Python.

    ``torch.broadcast_shapes`` imports ``torch.fx``'s symbolic shapes (and sympy) on its first call: 0.7 s of
    start-up.
    """
    n = max(len(a), len(b))
    out = []
    for x, y in zip((1,) * (n - len(a)) + tuple(a), (1,) * (n - len(b)) + tuple(b), strict=True):
        if x != y and 1 not in (x, y):
            raise RuntimeError(f"shapes {tuple(a)} and {tuple(b)} do not broadcast")
        out.append(y if x == 1 else x)
    return torch.Size(out)


def qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4); shapes broadcast."""
    w = q[..., :1]
    u = q[..., 1:]
    shape = _broadcast_shape(u.shape, v.shape)
    u = u.expand(shape)
    v = v.expand(shape)
    uv = torch.cross(u, v, dim=-1)
    uuv = torch.cross(u, uv, dim=-1)
    return v + 2.0 * (w * uv + uuv)


def qbetween(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Return the shortest-arc rotation taking direction u to direction v, both (..., 3), not necessarily unit.

    Antiparallel pairs get a 180° turn about an axis perpendicular to u. Zero vectors give identity.
    """
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    w = 1.0 + (u * v).sum(-1, keepdim=True)
    xyz = torch.cross(u, v, dim=-1)
    q = torch.cat((w, xyz), dim=-1)
    anti = w[..., 0] < 1e-7
    if bool(anti.any()):
        # pick the axis least aligned with u, and take the cross product for a perpendicular axis
        basis = torch.eye(3, dtype=u.dtype, device=u.device)
        idx = u.abs().argmin(dim=-1)
        perp = torch.cross(u, basis[idx], dim=-1)
        perp = perp / perp.norm(dim=-1, keepdim=True).clamp_min(_EPS)
        q_anti = torch.cat((torch.zeros_like(w), perp), dim=-1)
        q = torch.where(anti[..., None], q_anti, q)
    return qnormalize(q)


def qfix(q: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Make a quaternion sequence sign-continuous along ``dim`` (q and -q are the same rotation)."""
    q = q.movedim(dim, 0).clone()
    for t in range(1, q.shape[0]):
        flip = (q[t] * q[t - 1]).sum(-1, keepdim=True) < 0
        q[t] = torch.where(flip, -q[t], q[t])
    return q.movedim(0, dim)


def qslerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Spherical interpolation between unit quaternions a and b (..., 4) at fraction t (broadcasts to (...))."""
    t = torch.as_tensor(t, dtype=a.dtype, device=a.device)
    if t.dim() == a.dim() - 1:
        t = t[..., None]
    dot = (a * b).sum(-1, keepdim=True)
    b = torch.where(dot < 0, -b, b)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    small = sin < 1e-6
    wa = torch.where(small, 1.0 - t, torch.sin((1.0 - t) * theta) / sin.clamp_min(1e-12))
    wb = torch.where(small, t, torch.sin(t * theta) / sin.clamp_min(1e-12))
    return qnormalize(wa * a + wb * b)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) (w, x, y, z) → (..., 3, 3)."""
    q = qnormalize(q)
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = torch.stack(
        (
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ),
        dim=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices → (..., 4) unit quaternions with w ≥ 0 (numerically stable branch choice)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # four candidate solutions, each accurate when its leading component is large
    cand = torch.stack(
        (
            torch.stack((1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01), -1),
            torch.stack((m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20), -1),
            torch.stack((m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21), -1),
            torch.stack((m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22), -1),
        ),
        dim=-2,
    )  # (..., 4 candidates, 4)
    lead = torch.stack((1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1)
    best = lead.argmax(dim=-1)
    q = torch.gather(cand, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = qnormalize(q)
    return torch.where(q[..., :1] < 0, -q, q)


def axis_rotation_matrix(axis: str, angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` radians (...) about axis "X", "Y" or "Z" → (..., 3, 3)."""
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "Y":
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return torch.stack(rows, -1).reshape(angle.shape + (3, 3))


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise InputError(f"unknown Euler order {order!r}; expected one of {', '.join(EULER_ORDERS)}")
    return order


def euler_to_matrix(angles: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles (..., 3) in radians, ``angles[..., i]`` about axis ``order[i]`` → (..., 3, 3)."""
    order = _check_order(order)
    m = axis_rotation_matrix(order[0], angles[..., 0])
    m = m @ axis_rotation_matrix(order[1], angles[..., 1])
    return m @ axis_rotation_matrix(order[2], angles[..., 2])


def matrix_to_euler(m: torch.Tensor, order: str) -> torch.Tensor:
    """(..., 3, 3) → intrinsic Euler angles (..., 3) in radians for ``order``, the inverse of euler_to_matrix.

    The middle angle lies in [-π/2, π/2]; at gimbal lock the last angle is set to zero.
    """
    order = _check_order(order)
    i, j, k = (_AXIS[a] for a in order)
    # parity of the permutation (i, j, k): +1 for cyclic XYZ/YZX/ZXY, -1 otherwise
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # For R = Ri(a) Rj(b) Rk(c):  R[i, k] = sign * sin(b)
    sb = (sign * m[..., i, k]).clamp(-1.0, 1.0)
    b = torch.asin(sb)
    cb = torch.sqrt((1 - sb * sb).clamp_min(0.0))
    locked = cb < 1e-6
    a = torch.atan2(-sign * m[..., j, k], m[..., k, k])
    c = torch.atan2(-sign * m[..., i, j], m[..., i, i])
    # gimbal lock: c := 0 and a absorbs the remaining rotation, read from the j-row/column block
    a_locked = torch.atan2(sign * m[..., k, j], m[..., j, j])
    a = torch.where(locked, a_locked, a)
    c = torch.where(locked, torch.zeros_like(c), c)
    return torch.stack((a, b, c), dim=-1)


def quat_to_cont6d(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) → (..., 6): matrix column 0 then column 1."""
    m = quat_to_matrix(q)
    return torch.cat((m[..., :, 0], m[..., :, 1]), dim=-1)


def cont6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) → (..., 3, 3) by Gram-Schmidt on the two stored columns."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def axis_angle_to_quat(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Axis (..., 3) and angle (...) in radians → (..., 4)."""
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    half = angle[..., None] * 0.5
    return torch.cat((torch.cos(half), torch.sin(half) * axis), dim=-1)


def yaw_quat(angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` radians about +Y, (...) → (..., 4)."""
    half = angle * 0.5
    zero = torch.zeros_like(half)
    return torch.stack((torch.cos(half), zero, torch.sin(half), zero), dim=-1)
