"""Measuring a pose: the 27-joint array and the 70 raw values, vectorised in torch (official code).

Input joints are HumanML3D's 22 T2M joints in metres, Y up, the body facing +Z with its left at +X in the
first frame (what HumanML3D's ``new_joints`` and :mod:`pgr2m.data.procedural` produce). Values are in each kind's
unit (:mod:`pgr2m.posecodes.tables`): degrees for angle and relV, metres otherwise.

No per-frame heading normalisation is done, as in the official parser: relX/relZ are measured along the world
X/Z axes, so their labels are true of the body while it keeps the first frame's heading (official code).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch

from pgr2m.posecodes.tables import CATEGORIES, KINDS, KindName

__all__ = ["MeasureConfig", "joints27", "measure", "KIND_COLUMNS"]


@dataclass(frozen=True)
class MeasureConfig:
    """Constants of the joint measurements (official code)."""

    finger_m: float = 0.1367  # wrist → middle-finger joint distance, PoseScript's SMPL-H mean (official code)
    eps: float = 1e-12  # normaliser guard: a zero-length vector becomes a zero vector (official code)
    clamp_cosine: bool = True  # clamp cosines to [−1, 1] before arccos (the official code does not: official code)


def _unit(v: torch.Tensor, eps: float) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(eps)


def joints27(joints: torch.Tensor, config: MeasureConfig = MeasureConfig()) -> torch.Tensor:
    """(N, 22, 3) → (N, 27, 3): append left/right middle2, left/right hand and torso (official code)."""
    elbows, wrists = joints[:, 18:20], joints[:, 20:22]  # (N, 2, 3) left, right
    middle2 = wrists + config.finger_m * _unit(wrists - elbows, config.eps)
    hands = (wrists + middle2) * 0.5
    torso = (joints[:, 0] + joints[:, 12] + joints[:, 9]) / 3.0  # mean of pelvis, neck, spine3
    return torch.cat((joints, middle2, hands, torso[:, None]), dim=1)


def _columns(kind: KindName) -> list[int]:
    return [c.index for c in CATEGORIES if c.kind is kind]


# category indices of each kind (contiguous ranges in category order)
KIND_COLUMNS: dict[KindName, list[int]] = {k: _columns(k) for k in KINDS}


@functools.lru_cache(maxsize=64)
def _index(kind: KindName, slot: int, device: torch.device) -> torch.Tensor:
    return torch.tensor([CATEGORIES[i].joints[slot] for i in KIND_COLUMNS[kind]], device=device)


_AXIS = {KindName.REL_X: 0, KindName.REL_Y: 1, KindName.REL_Z: 2}


def measure(joints: torch.Tensor, config: MeasureConfig = MeasureConfig()) -> torch.Tensor:
    """(N, 22, 3) joints → (N, 70) raw values in category order (angle/relV in degrees, others in metres)."""
    dev = joints.device
    j27 = joints27(joints, config)
    out: list[torch.Tensor] = []
    # angle: at the vertex b of (a, b, c), between b→c and b→a (official code)
    a, b, c = (j27[:, _index(KindName.ANGLE, s, dev)] for s in range(3))
    cos = (_unit(c - b, config.eps) * _unit(a - b, config.eps)).sum(-1)
    out.append(torch.rad2deg(torch.acos(cos.clamp(-1.0, 1.0) if config.clamp_cosine else cos)))
    # distance (official code)
    a, b = (j27[:, _index(KindName.DISTANCE, s, dev)] for s in range(2))
    out.append((a - b).norm(dim=-1))
    # relative position along one axis: first minus second (official code)
    for kind in (KindName.REL_X, KindName.REL_Y, KindName.REL_Z):
        ax = _AXIS[kind]
        out.append(j27[:, _index(kind, 0, dev), ax] - j27[:, _index(kind, 1, dev), ax])
    # orientation w.r.t. the vertical: arccos |u_y| of the unit segment A→B (official code)
    a, b = (j27[:, _index(KindName.REL_V, s, dev)] for s in range(2))
    uy = _unit(b - a, config.eps)[..., 1].abs()
    out.append(torch.rad2deg(torch.acos(uy.clamp(max=1.0) if config.clamp_cosine else uy)))
    # ground contact: height above the lowest of the 27 joints of the frame (official code)
    low = j27[..., 1].amin(dim=1, keepdim=True)
    out.append(j27[:, _index(KindName.GROUND, 0, dev), 1] - low)
    return torch.cat(out, dim=1)
