"""Measuring a pose: the 27-joint array and the 70 raw values (official code), for NumPy arrays and torch tensors.

Input joints are HumanML3D's 22 T2M joints in metres, Y up, the body facing +Z with its left at +X in the
first frame (what HumanML3D's ``new_joints`` and :mod:`pgr2m.data.procedural` produce). Values are in each kind's
unit (:mod:`pgr2m.posecodes.tables`): degrees for angle and relV, metres otherwise.

No per-frame heading normalisation is done, as in the official parser: relX/relZ are measured along the world
X/Z axes, so their labels are true of the body while it keeps the first frame's heading (official code).

One algorithm serves both array libraries: NumPy inputs are measured with NumPy (so the torch-free commands,
``pgr2m posecodes`` among them, never import torch) and tensors with torch (on their device, differentiable, as
the label solver of :mod:`pgr2m.pipeline.label_moves` needs). A float32 input is measured in float32 like the
official parser, and there the two give bit-identical values: every step is a correctly rounded elementwise
operation — the 3-term dot products are written out, not left to a library reduction whose summation order
differs; square roots and arccos are computed in float64 and rounded once to float32 (torch's float32 square
root on CPU is not correctly rounded: it differs from NumPy's in the last bit for ~0.7 % of the distances of
real mocap). A float64 input stays float64; there torch's square root still differs from NumPy's in the last
bit now and then, so the two agree to ~1e-13 (degrees or metres), not bit for bit. :func:`pgr2m.posecodes.parse`
measures CPU data with NumPy, so its bins never depend on this.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from pgr2m.posecodes.tables import CATEGORIES, KINDS, KindName

__all__ = ["MeasureConfig", "joints27", "measure", "KIND_COLUMNS"]

_DEG_PER_RAD = 180.0 / math.pi


@dataclass(frozen=True)
class MeasureConfig:
    """Constants of the joint measurements (official code)."""

    finger_m: float = 0.1367  # wrist → middle-finger joint distance, PoseScript's SMPL-H mean (official code)
    eps: float = 1e-12  # normaliser guard: a zero-length vector becomes a zero vector (official code)
    clamp_cosine: bool = True  # clamp cosines to [−1, 1] before arccos (the official code does not: official code)


class _Ops(NamedTuple):
    """The few operations whose spelling differs between NumPy and torch; everything else is shared syntax."""

    cat: Callable[[list, int], Any]  # concatenate along an axis
    sqrt: Callable[[Any], Any]  # in float64, rounded once to the input's dtype
    acos_deg: Callable[[Any], Any]  # degrees of arccos, in float64, rounded once to the input's dtype
    amin: Callable[[Any, int], Any]  # minimum along an axis, keeping it


def _numpy_sqrt(x: np.ndarray) -> np.ndarray:
    return np.sqrt(x.astype(np.float64)).astype(x.dtype)


def _numpy_acos_deg(x: np.ndarray) -> np.ndarray:
    return (np.arccos(x.astype(np.float64)) * _DEG_PER_RAD).astype(x.dtype)


_NUMPY = _Ops(cat=lambda parts, axis: np.concatenate(parts, axis=axis), sqrt=_numpy_sqrt, acos_deg=_numpy_acos_deg,
              amin=lambda x, axis: x.min(axis=axis, keepdims=True))


@functools.lru_cache(maxsize=1)
def _torch_ops() -> _Ops:
    import torch  # only reached with a tensor input, so torch is loaded already

    def sqrt(x: torch.Tensor) -> torch.Tensor:
        return torch.sqrt(x.to(torch.float64)).to(x.dtype)

    def acos_deg(x: torch.Tensor) -> torch.Tensor:
        return (torch.acos(x.to(torch.float64)) * _DEG_PER_RAD).to(x.dtype)

    return _Ops(cat=lambda parts, axis: torch.cat(parts, dim=axis), sqrt=sqrt, acos_deg=acos_deg,
                amin=lambda x, axis: x.amin(dim=axis, keepdim=True))


def _ops_for(x: Any) -> _Ops:
    return _NUMPY if isinstance(x, np.ndarray) else _torch_ops()


def _dot(a: Any, b: Any) -> Any:
    """Row-wise dot product over the last axis (of size 3), summed in a fixed order."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _unit(v: Any, eps: float, ops: _Ops) -> Any:
    return v / ops.sqrt(_dot(v, v))[..., None].clip(min=eps)


def joints27(joints: Any, config: MeasureConfig = MeasureConfig()) -> Any:
    """(N, 22, 3) → (N, 27, 3): append left/right middle2, left/right hand and torso (official code)."""
    ops = _ops_for(joints)
    elbows, wrists = joints[:, 18:20], joints[:, 20:22]  # (N, 2, 3) left, right
    middle2 = wrists + config.finger_m * _unit(wrists - elbows, config.eps, ops)
    hands = (wrists + middle2) * 0.5
    torso = (joints[:, 0] + joints[:, 12] + joints[:, 9]) / 3.0  # mean of pelvis, neck, spine3
    return ops.cat([joints, middle2, hands, torso[:, None]], 1)


def _columns(kind: KindName) -> list[int]:
    return [c.index for c in CATEGORIES if c.kind is kind]


# category indices of each kind (contiguous ranges in category order)
KIND_COLUMNS: dict[KindName, list[int]] = {k: _columns(k) for k in KINDS}


@functools.lru_cache(maxsize=32)
def _index(kind: KindName, slot: int) -> np.ndarray:
    """Return the 27-joint indices (C_kind,) of one joint slot of each category of a kind."""
    return np.array([CATEGORIES[i].joints[slot] for i in KIND_COLUMNS[kind]], dtype=np.int64)


_AXIS = {KindName.REL_X: 0, KindName.REL_Y: 1, KindName.REL_Z: 2}


def measure(joints: Any, config: MeasureConfig = MeasureConfig()) -> Any:
    """(N, 22, 3) joints → (N, 70) raw values in category order (angle/relV in degrees, others in metres).

    A NumPy array in gives a NumPy array out, a tensor a tensor (same dtype and device); for float32 joints the
    values are bit-identical either way (module docstring).
    """
    ops = _ops_for(joints)
    j27 = joints27(joints, config)
    out: list[Any] = []
    # angle: at the vertex b of (a, b, c), between b→c and b→a (official code)
    a, b, c = (j27[:, _index(KindName.ANGLE, s)] for s in range(3))
    cos = _dot(_unit(c - b, config.eps, ops), _unit(a - b, config.eps, ops))
    out.append(ops.acos_deg(cos.clip(-1.0, 1.0) if config.clamp_cosine else cos))
    # distance (official code)
    a, b = (j27[:, _index(KindName.DISTANCE, s)] for s in range(2))
    out.append(ops.sqrt(_dot(a - b, a - b)))
    # relative position along one axis: first minus second (official code)
    for kind in (KindName.REL_X, KindName.REL_Y, KindName.REL_Z):
        ax = _AXIS[kind]
        out.append(j27[:, _index(kind, 0), ax] - j27[:, _index(kind, 1), ax])
    # orientation w.r.t. the vertical: arccos |u_y| of the unit segment A→B (official code)
    a, b = (j27[:, _index(KindName.REL_V, s)] for s in range(2))
    uy = abs(_unit(b - a, config.eps, ops)[..., 1])
    out.append(ops.acos_deg(uy.clip(max=1.0) if config.clamp_cosine else uy))
    # ground contact: height above the lowest of the 27 joints of the frame (official code)
    low = ops.amin(j27[..., 1], 1)
    out.append(j27[:, _index(KindName.GROUND, 0), 1] - low)
    return ops.cat(out, 1)
