"""The pose-code encoder E_p's learned part: the pose codebook 𝐂 (paper Sec. III-B, eq. 2; official code).

A frame's pose latent is the sum of the codebook rows of its active pose codes: ẑ = Z · 𝐂 with Z the multi-hot
(B, T′, P) over P = 392 codes (exactly 70 active, one per category) and 𝐂 (P, D). No bias, no normalisation.
The pose parser that produces Z lives in :mod:`pgr2m.posecodes`.
"""

from __future__ import annotations

import torch
from torch import nn

from pgr2m.errors import InputError

__all__ = ["NUM_POSE_CODES", "PoseCodeEncoder"]

# P: 70 categories expand to 392 codes (official code; paper's "N = 70" counts categories)
NUM_POSE_CODES = 392


class PoseCodeEncoder(nn.Module):
    """ẑ = Z · C. ``codebook.weight`` is (P, D) (official name ``pc_encoder.codebook.weight``)."""

    def __init__(self, num_codes: int = NUM_POSE_CODES, width: int = 512):
        super().__init__()
        self.num_codes = num_codes
        self.codebook = nn.Embedding(num_codes, width)
        # official (CoMo-inherited) asymmetric init: U[−1/num_codes, +1/width] (official code)
        nn.init.uniform_(self.codebook.weight, -1.0 / num_codes, 1.0 / width)

    def forward(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, T′, P) multi-hot (bool or float) → (B, T′, D)."""
        if pose.shape[-1] != self.num_codes:
            raise InputError(f"pose codes have {pose.shape[-1]} entries per frame, expected {self.num_codes}")
        return pose.to(self.codebook.weight.dtype) @ self.codebook.weight
