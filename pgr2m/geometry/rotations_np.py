"""The rotation conventions of :mod:`pgr2m.geometry.rotations`, in NumPy float64, for torch-free paths.

Exporting, realising generated joints on the rig and reading BVH must not need torch (a process that only
exports should start in a fraction of a second), so the inverse kinematics, the rig and the BVH writer use
these. Two array back-ends because the torch one must work on autograd tensors and devices for the model and
data pipeline, and this one must not import torch; ``tests/geometry/test_rotations_np.py`` checks every function here
against its torch twin and SciPy. Same conventions: quaternions (w, x, y, z), Hamilton product, acting on
column vectors; rotation matrices act on column vectors; Euler angles intrinsic in the listed order
(``"ZXY"`` → Rz @ Rx @ Ry).

Shapes: ``(..., 4)`` quaternions, ``(..., 3, 3)`` matrices, ``(..., 3)`` vectors or Euler angles.
"""

from __future__ import annotations

import numpy as np

from pgr2m.errors import InputError

__all__ = [
    "EULER_ORDERS",
    "cross",
    "qmul",
    "qinv",
    "qrot",
    "qnormalize",
    "qbetween",
    "qfix",
    "qslerp",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_rotation_matrix",
    "matrix_to_euler",
    "axis_angle_to_quat",
    "euler_to_quat",
]

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_EPS = 1e-12


def qnormalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions (..., 4) to unit length (zero stays zero)."""
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), _EPS)


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) quaternions (broadcasting)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b, np.float64))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def qinv(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions (the conjugate)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) vectors (broadcasting; faster than np.cross on small arrays)."""
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    out = np.empty(np.broadcast_shapes(u.shape, v.shape), dtype=np.result_type(u, v, np.float64))
    out[..., 0] = uy * vz - uz * vy
    out[..., 1] = uz * vx - ux * vz
    out[..., 2] = ux * vy - uy * vx
    return out


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4); shapes broadcast."""
    w = q[..., :1]
    u = q[..., 1:]
    uv = cross(u, v)
    return v + 2.0 * (w * uv + cross(u, uv))


def qbetween(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Return the shortest-arc rotation taking direction u to direction v (..., 3); antiparallel: 180° turn."""
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), _EPS)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)
    w = 1.0 + (u * v).sum(-1, keepdims=True)
    q = np.concatenate((w, cross(u, v)), axis=-1)
    anti = w[..., 0] < 1e-7
    if anti.any():
        basis = np.eye(3)[np.abs(u).argmin(axis=-1)]
        perp = cross(u, basis)
        perp = perp / np.maximum(np.linalg.norm(perp, axis=-1, keepdims=True), _EPS)
        q = np.where(anti[..., None], np.concatenate((np.zeros_like(w), perp), axis=-1), q)
    return qnormalize(q)


def qfix(q: np.ndarray, axis: int = 0, start_positive: bool = False) -> np.ndarray:
    """Make a quaternion sequence sign-continuous along ``axis`` (q and −q are the same rotation).

    ``start_positive``: first make the first element's w ≥ 0, so the whole sequence has one canonical sign.

    Same result as the torch :func:`pgr2m.geometry.rotations.qfix` (tested against it) except where a dot
    product of consecutive quaternions is exactly 0 (a 180° step: either sign is as near)."""
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0)
    if start_positive:
        q = np.where(q[:1, ..., :1] < 0, -q, q)
    # frame t flips when the product of the signs of the consecutive dot products up to t is negative
    step = np.where((q[1:] * q[:-1]).sum(-1, keepdims=True) < 0, -1.0, 1.0)
    sign = np.concatenate((np.ones_like(step[:1]), np.cumprod(step, axis=0)), axis=0)
    return np.moveaxis(q * sign, 0, axis)


def qslerp(a: np.ndarray, b: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation between unit quaternions a and b (..., 4) at fraction t (...)."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == a.ndim - 1:
        t = t[..., None]
    dot = (a * b).sum(-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.minimum(np.abs(dot), 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.maximum(sin, 1e-12)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(small, t, np.sin(t * theta) / safe)
    return qnormalize(wa * a + wb * b)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) → (..., 3, 3)."""
    w, x, y, z = np.moveaxis(qnormalize(q), -1, 0)
    m = np.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        axis=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 4) unit quaternions with w ≥ 0 (stable branch choice)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    cand = np.stack(
        (
            np.stack((1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01), -1),
            np.stack((m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20), -1),
            np.stack((m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21), -1),
            np.stack((m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22), -1),
        ),
        axis=-2,
    )  # (..., 4 candidates, 4)
    lead = np.stack((1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1)
    best = lead.argmax(axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = qnormalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def axis_rotation_matrix(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` radians (...) about "X", "Y" or "Z" → (..., 3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "Y":
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return np.stack(rows, -1).reshape(angle.shape + (3, 3))


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Convert rotation matrices (..., 3, 3) to intrinsic Euler angles (..., 3) in radians.

    The middle angle is in [−π/2, π/2]; at gimbal lock the last angle is zero (as
    :func:`pgr2m.geometry.rotations.matrix_to_euler`).
    """
    order = order.upper()
    if order not in EULER_ORDERS:
        raise InputError(f"unknown Euler order {order!r}; expected one of {', '.join(EULER_ORDERS)}")
    i, j, k = (_AXIS[a] for a in order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sb = np.clip(sign * m[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    locked = np.sqrt(np.maximum(1 - sb * sb, 0.0)) < 1e-6
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    a = np.where(locked, np.arctan2(sign * m[..., k, j], m[..., j, j]), a)
    c = np.where(locked, 0.0, c)
    return np.stack((a, b, c), axis=-1)


def axis_angle_to_quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Axis (..., 3) and angle (...) in radians → (..., 4)."""
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    half = np.asarray(angle, dtype=np.float64)[..., None] * 0.5
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """Convert intrinsic rotations about the axes of ``order``, angles (..., n) in radians, to quaternions (..., 4).

    ``angles[..., i]`` turns about axis ``order[i]``, each turn in the frame the previous ones left: the
    rotation is R(order[0]) · R(order[1]) · … (as :func:`pgr2m.geometry.rotations.euler_to_matrix`). ``order``
    is any string of X, Y and Z — the six Tait–Bryan orders, proper Euler orders such as "ZXZ", or fewer axes,
    as a BVH joint's rotation channels may list; an empty order is the identity.
    """
    order = order.upper()
    angles = np.asarray(angles, dtype=np.float64)
    if any(a not in _AXIS for a in order) or angles.shape[-1:] != (len(order),):
        raise InputError(f"Euler angles {angles.shape} do not match the axes {order!r} (X, Y or Z, one angle each)")
    q = np.zeros(angles.shape[:-1] + (4,))
    q[..., 0] = 1.0
    for i, a in enumerate(order):
        axis = np.zeros(3)
        axis[_AXIS[a]] = 1.0
        q = qmul(q, axis_angle_to_quat(np.broadcast_to(axis, angles.shape[:-1] + (3,)), angles[..., i]))
    return q
