"""Forward kinematics on a parent array (standard convention: each local rotation is relative to its parent joint).

``offsets`` (J, 3) are rest-pose bone vectors in the parent's frame; ``local_rotations`` (T, J, 4) quaternions
(w, x, y, z); the root's rotation is global. Positions (T, J, 3) = parent position + parent world rotation · offset.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch

from pgr2m.geometry.rotations import qmul, qrot

__all__ = ["FKResult", "forward_kinematics", "bone_lengths"]


class FKResult(NamedTuple):
    """World positions and rotations from :func:`forward_kinematics`."""

    positions: torch.Tensor  # (T, J, 3)
    world_rotations: torch.Tensor  # (T, J, 4)


def forward_kinematics(
    local_rotations: torch.Tensor,
    root_positions: torch.Tensor,
    offsets: torch.Tensor,
    parents: Sequence[int],
) -> FKResult:
    """local_rotations (T, J, 4), root_positions (T, 3), offsets (J, 3) → world positions and rotations."""
    t, j, _ = local_rotations.shape
    if len(parents) != j or offsets.shape != (j, 3):
        raise ValueError(f"FK got {j} rotations, {len(parents)} parents and offsets {tuple(offsets.shape)}")
    offsets = offsets.to(local_rotations)
    pos: list[torch.Tensor] = [root_positions.to(local_rotations)]
    rot: list[torch.Tensor] = [local_rotations[:, 0]]
    for i in range(1, j):
        p = parents[i]
        pos.append(pos[p] + qrot(rot[p], offsets[i].expand(t, 3)))
        rot.append(qmul(rot[p], local_rotations[:, i]))
    return FKResult(torch.stack(pos, dim=1), torch.stack(rot, dim=1))


def bone_lengths(positions: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    """(T, J, 3) → (T, J) lengths of the bone parent→j (0 for the root)."""
    par = torch.tensor([max(p, 0) for p in parents], device=positions.device)
    lengths = (positions - positions[:, par]).norm(dim=-1)
    lengths[:, 0] = 0.0
    return lengths
