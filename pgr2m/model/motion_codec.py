"""The motion encoder ℰ and decoder 𝒟: T2M-GPT's 1-D CNN (paper Sec. III-C; official code).

The encoder maps a motion M (B, T, F) to a latent sequence h (B, T′, D) with T′ = T / 4 (two stride-2 stages);
the decoder maps a fused latent 𝐅 (B, T′, D) back to (B, T, F). Each stage has a Resnet1D of pre-activation
dilated residual blocks whose dilations 3⁰…3^(depth−1) are applied in **reverse** order (9, 3, 1), as the
official constructor does by default, in both encoder and decoder.

Layout (official parameter names in brackets, for the key map in :mod:`pgr2m.interop.official_tokenizer`):

* encoder: ``input`` conv k3 [model.0] + ReLU, per stage ``down.i.conv`` k4 s2 p1 [model.(2+i).0] then
  ``down.i.res`` [model.(2+i).1], ``output`` conv k3 [model.(2+down_t)];
* decoder: ``input`` conv k3 [model.0] + ReLU, per stage ``up.i.res`` [model.(2+i).0], nearest ×2 upsample,
  ``up.i.conv`` k3 [model.(2+i).2]; ``post`` conv k3 [model.(2+down_t)] + ReLU, ``output`` conv k3 → F
  [model.(4+down_t)].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as fn

__all__ = ["CodecConfig", "ResidualBlock", "DilatedStack", "MotionEncoder", "MotionDecoder"]


@dataclass(frozen=True)
class CodecConfig:
    """Sizes of the 1-D CNN (official code; the paper defers to T2M-GPT, Sec. III-C)."""

    feature_dim: int = 263  # F: HumanML3D feature width (paper Sec. IV-A)
    width: int = 512  # D: channels and latent width D_c = 512 (paper Sec. IV-B)
    down_t: int = 2  # number of stride-2 stages: temporal factor 4 = stride l (paper Sec. III-B, IV-B)
    depth: int = 3  # residual blocks per stage (code: --depth 3)
    dilation_growth: int = 3  # dilations 1, 3, 9 applied as 9, 3, 1 (code: --dilation-growth-rate 3)

    @property
    def factor(self) -> int:
        """Frames per latent frame: T / T′ = 2^down_t."""
        return 2 ** self.down_t


class ResidualBlock(nn.Module):
    """Pre-activation block: x + conv1x1(relu(conv3_dilated(relu(x)))). Shapes (B, D, T) → (B, D, T)."""

    def __init__(self, width: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Add the block's residual: x (B, D, T) → (B, D, T)."""
        return x + self.conv2(fn.relu(self.conv1(fn.relu(x))))


class DilatedStack(nn.Module):
    """``depth`` residual blocks, dilations growth^(depth−1) … growth^0 (reversed, as the official code)."""

    def __init__(self, width: int, depth: int, growth: int):
        super().__init__()
        dilations = [growth ** i for i in range(depth)][::-1]
        self.blocks = nn.ModuleList(ResidualBlock(width, d) for d in dilations)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Run the residual blocks in order: x (B, D, T) → (B, D, T)."""
        for block in self.blocks:
            x = block(x)
        return x


class _Down(nn.Module):
    def __init__(self, cfg: CodecConfig):
        super().__init__()
        self.conv = nn.Conv1d(cfg.width, cfg.width, 4, stride=2, padding=1)
        self.res = DilatedStack(cfg.width, cfg.depth, cfg.dilation_growth)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.res(self.conv(x))


class _Up(nn.Module):
    def __init__(self, cfg: CodecConfig):
        super().__init__()
        self.res = DilatedStack(cfg.width, cfg.depth, cfg.dilation_growth)
        self.conv = nn.Conv1d(cfg.width, cfg.width, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(fn.interpolate(self.res(x), scale_factor=2, mode="nearest"))


class MotionEncoder(nn.Module):
    """ℰ: (B, T, F) → (B, T′, D), T′ = floor(T / 4) for the default two stages."""

    def __init__(self, cfg: CodecConfig):
        super().__init__()
        self.input = nn.Conv1d(cfg.feature_dim, cfg.width, 3, padding=1)
        self.down = nn.ModuleList(_Down(cfg) for _ in range(cfg.down_t))
        self.output = nn.Conv1d(cfg.width, cfg.width, 3, padding=1)

    def forward(self, motion: torch.Tensor) -> torch.Tensor:
        """Encode a motion (B, T, F) to latents (B, T′, D)."""
        x = fn.relu(self.input(motion.transpose(1, 2)))  # (B, F, T) → (B, D, T)
        for stage in self.down:
            x = stage(x)  # (B, D, T/2^i)
        return self.output(x).transpose(1, 2)  # (B, T′, D)


class MotionDecoder(nn.Module):
    """𝒟: (B, T′, D) → (B, 4·T′, F)."""

    def __init__(self, cfg: CodecConfig):
        super().__init__()
        self.input = nn.Conv1d(cfg.width, cfg.width, 3, padding=1)
        self.up = nn.ModuleList(_Up(cfg) for _ in range(cfg.down_t))
        self.post = nn.Conv1d(cfg.width, cfg.width, 3, padding=1)
        self.output = nn.Conv1d(cfg.width, cfg.feature_dim, 3, padding=1)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Decode latents (B, T′, D) to a motion (B, T, F)."""
        x = fn.relu(self.input(latent.transpose(1, 2)))  # (B, D, T′)
        for stage in self.up:
            x = stage(x)  # (B, D, 2·t)
        return self.output(fn.relu(self.post(x))).transpose(1, 2)  # (B, T, F)
