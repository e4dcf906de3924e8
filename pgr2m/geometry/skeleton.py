"""Skeletons: HumanML3D's 22-joint T2M skeleton and KIT-ML's 21-joint one.

Facts from the HumanML3D parameters (official code). Joint indices are those of the feature
layout; parents are derived from the kinematic chains. Conventions are those of
:mod:`pgr2m.geometry.rotations`: Y up, the
template faces +Z, the body's left is +X.

The canonical bone lengths of the T2M skeleton (HumanML3D's target clip 000021) were measured on the HumanML3D
repository's example clip, whose joints were rebuilt on that uniform skeleton (every bone is constant to 2e-7 m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch loads on first use: exporting and reading motions do not need it
    import torch

__all__ = ["Skeleton", "T2M", "KIT", "skeleton_for_joints"]


@dataclass(frozen=True)
class Skeleton:
    """A named joint tree with HumanML3D's feature-process metadata.

    ``raw_offsets`` are unit directions of each bone in the template (J, 3); ``bone_lengths_m`` the canonical lengths;
    ``canonical_offsets`` (J, 3) their product, the target skeleton of the uniform-skeleton step.
    """

    name: str
    joint_names: tuple[str, ...]
    chains: tuple[tuple[int, ...], ...]
    raw_offsets: tuple[tuple[float, float, float], ...]
    bone_lengths_m: tuple[float, ...]  # per joint, 0 for the root
    lower_leg: tuple[int, int]  # the two joints whose bones (parent→j) give the leg length for the scale ratio
    feet_left: tuple[int, int]
    feet_right: tuple[int, int]
    face_joints: tuple[int, int, int, int]  # r_hip, l_hip, r_shoulder, l_shoulder
    contact_order: tuple[int, int, int, int]  # joints of the 4 foot-contact feature dims, in feature order
    feet_threshold: float  # squared displacement per frame below which a foot is in contact (m²)
    fps: float
    left_right_pairs: tuple[tuple[int, int], ...] = field(default=())

    @property
    def num_joints(self) -> int:
        """Number of joints J."""
        return len(self.joint_names)

    @property
    def parents(self) -> tuple[int, ...]:
        """Parent index of every joint (−1 for the root), from the kinematic chains."""
        par = [-1] * self.num_joints
        for chain in self.chains:
            for a, b in zip(chain[:-1], chain[1:], strict=True):
                par[b] = a
        return tuple(par)

    @property
    def feature_dim(self) -> int:
        """4 + 3(J−1) + 6(J−1) + 3J + 4 = 12J − 1 (263 for 22 joints, 251 for 21)."""
        return 12 * self.num_joints - 1

    def canonical_offsets(self, dtype: torch.dtype | None = None) -> torch.Tensor:
        """Return the rest offsets (J, 3) in metres: unit directions scaled by the bone lengths (float64)."""
        import torch

        dtype = torch.float64 if dtype is None else dtype
        raw = torch.tensor(self.raw_offsets, dtype=dtype)
        return raw * torch.tensor(self.bone_lengths_m, dtype=dtype)[:, None]

    def mirror_permutation(self) -> list[int]:
        """Joint index permutation that swaps left and right (for mirror augmentation)."""
        perm = list(range(self.num_joints))
        for a, b in self.left_right_pairs:
            perm[a], perm[b] = b, a
        return perm

    def index(self, name: str) -> int:
        """Return the index of joint ``name``; an InputError lists the known names."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            known = ", ".join(self.joint_names)
            raise KeyError(f"joint {name!r} is not in the {self.name} skeleton; known: {known}") from None


T2M = Skeleton(
    name="t2m",
    joint_names=(
        "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
        "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
        "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    ),
    chains=((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21), (9, 13, 16, 18, 20)),
    raw_offsets=(
        (0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, -1, 0), (0, 1, 0), (0, -1, 0),
        (0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0), (1, 0, 0), (-1, 0, 0), (0, 0, 1),
        (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0), (0, -1, 0),
    ),
    bone_lengths_m=(
        0.0, 0.103074, 0.109883, 0.131568, 0.393623, 0.390188, 0.14319, 0.432433, 0.425643, 0.057365, 0.143382,
        0.149419, 0.21936, 0.137487, 0.143383, 0.103039, 0.131614, 0.122984, 0.25684, 0.263092, 0.266012, 0.269876,
    ),
    lower_leg=(5, 8),
    feet_left=(7, 10),
    feet_right=(8, 11),
    face_joints=(2, 1, 17, 16),
    contact_order=(7, 10, 8, 11),
    feet_threshold=0.002,
    fps=20.0,
    left_right_pairs=((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21)),
)  # fmt: skip

# KIT-ML: left/right naming of KIT joints is inconsistent between sources, so names here are positional
# descriptions; use indices. Bone lengths are not known here (KIT data is in a larger unit); they default to 1 and
# the uniform-skeleton step then keeps the source lengths' ratios only if a target is measured from data.
KIT = Skeleton(
    name="kit",
    joint_names=(
        "root", "torso", "chest", "neck", "head", "arm_a_shoulder", "arm_a_elbow", "arm_a_wrist", "arm_b_shoulder",
        "arm_b_elbow", "arm_b_wrist", "leg_a_hip", "leg_a_knee", "leg_a_ankle", "leg_a_heel", "leg_a_toe",
        "leg_b_hip", "leg_b_knee", "leg_b_ankle", "leg_b_heel", "leg_b_toe",
    ),
    chains=((0, 11, 12, 13, 14, 15), (0, 16, 17, 18, 19, 20), (0, 1, 2, 3, 4), (3, 5, 6, 7), (3, 8, 9, 10)),
    raw_offsets=(
        (0, 0, 0), (0, 1, 0), (0, 1, 0), (0, 1, 0), (0, 1, 0), (1, 0, 0), (0, -1, 0), (0, -1, 0), (-1, 0, 0),
        (0, -1, 0), (0, -1, 0), (1, 0, 0), (0, -1, 0), (0, -1, 0), (0, 0, 1), (0, 0, 1), (-1, 0, 0), (0, -1, 0),
        (0, -1, 0), (0, 0, 1), (0, 0, 1),
    ),
    bone_lengths_m=(0.0,) + (1.0,) * 20,
    lower_leg=(17, 18),
    feet_left=(19, 20),
    feet_right=(14, 15),
    face_joints=(11, 16, 5, 8),
    contact_order=(19, 20, 14, 15),
    feet_threshold=0.05,
    fps=12.5,
    left_right_pairs=((5, 8), (6, 9), (7, 10), (11, 16), (12, 17), (13, 18), (14, 19), (15, 20)),
)  # fmt: skip


def skeleton_for_joints(num_joints: int) -> Skeleton:
    """Return the skeleton with ``num_joints`` joints (22 → T2M, 21 → KIT)."""
    if num_joints == T2M.num_joints:
        return T2M
    if num_joints == KIT.num_joints:
        return KIT
    raise ValueError(f"no skeleton has {num_joints} joints; expected 22 (HumanML3D) or 21 (KIT-ML)")
