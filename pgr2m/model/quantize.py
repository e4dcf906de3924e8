"""Attention-based residual vector quantization (paper Sec. III-D, eqs. 3–6, 13–15; official code).

One :class:`AttentionQuantizer` stage holds a codebook R (K, D) and projections W_Q, W_K, W_V. For
residual vectors x (N, D): 𝐐 = RMSNorm(x W_Q), 𝐊 = RMSNorm(R W_K), 𝐕 = R W_V, logits = 𝐐 𝐊ᵀ / √D_k; the hard
choice is the argmax and the quantized residual is r̂ = 𝐕[argmax] (eq. 5–6). :class:`ResidualQuantizer` stacks
S stages on r⁽ˢ⁺¹⁾ = r⁽ˢ⁾ − sg(r̂⁽ˢ⁾) (eq. 3) and returns R̂ = Σ_s r̂⁽ˢ⁾.

Where paper and official code differ, the code is followed (it produced the published numbers):

* eq. 13's soft term ‖r̂_soft − r‖² is computed with the straight-through one-hot (forward value hard,
  gradient of the softmax), as the code does (official code);
* the entropy (eq. 15) is taken on logits / 0.01 (row 8);
* quantize dropout (row 6), off unless configured;
* codebooks start at zero and copy the first K residuals of the first training batch; the "initialised"
  flag is a persistent buffer here, so a resumed run does **not** re-initialise
  (fixing the official bug, official code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.distributed as dist
from torch import nn
from torch.nn import functional as fn

__all__ = ["QuantizerConfig", "RMSNorm", "StageOutput", "RVQOutput", "AttentionQuantizer",
           "ResidualQuantizer", "perplexity_from_indices"]


@dataclass(frozen=True)
class QuantizerConfig:
    """Residual quantizer settings (paper Sec. IV-B unless noted)."""

    width: int = 512  # D = D_k = D_v = 512 (paper Sec. IV-B; code: to_q/to_k/to_v 512 → 512)
    num_stages: int = 6  # S = 6 RVQ stages (paper Sec. IV-B)
    codebook_size: int = 512  # K = N_r = 512 residual codes per stage (paper Sec. IV-B)
    beta: float = 0.25  # β on the codebook term of eq. 13 (paper Sec. IV-B)
    entropy_temperature: float = 0.01  # logits / 0.01 before the entropy (code only, official code)
    quantize_dropout_prob: float = 0.2  # P(drop trailing stages) per batch (code only, official code)
    quantize_dropout_cutoff: int = 0  # keep stages 0..k with k ~ U{cutoff, …, S−1} (code: cutoff index 0)


class RMSNorm(nn.Module):
    """x / rms(x) · g over the last dim, eps 1e-5, in fp32, gain initialised to 1 (official code)."""

    def __init__(self, dim: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise x (…, D) by its root mean square (computed in float32), then scale."""
        x32 = x.float()
        y = x32 * torch.rsqrt(x32.pow(2).mean(-1, keepdim=True) + self.eps)
        return (y * self.weight.float()).to(x.dtype)


class StageOutput(NamedTuple):
    """One stage on N vectors.

    ``quantized`` (N, D): forward value V[idx], identity gradient to the input; ``indices`` (N,) int64;
    ``loss`` = A + B + C of eq. 13 (scalar); ``entropy`` the eq. 15 inner term (scalar).
    """

    quantized: torch.Tensor
    indices: torch.Tensor
    loss: torch.Tensor
    entropy: torch.Tensor


class RVQOutput(NamedTuple):
    """Residual stack on (B, T′, D).

    ``quantized`` R̂ (B, T′, D); ``indices`` (B, S, T′) int64, −1 for stages skipped by quantize dropout;
    ``loss`` / ``entropy`` averaged over the active stages; ``active`` the stage count run;
    ``perplexity`` (S,) per-batch perplexity per stage (NaN for skipped stages).
    """

    quantized: torch.Tensor
    indices: torch.Tensor
    loss: torch.Tensor
    entropy: torch.Tensor
    active: int
    perplexity: torch.Tensor


def perplexity_from_indices(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """exp(−Σ u log(u + 1e-7)), u the histogram of ``indices`` (any shape, in [0, K)); eq. 19 inner term."""
    flat = indices.reshape(-1)
    flat = flat[flat >= 0]
    if flat.numel() == 0:
        return torch.tensor(float("nan"))
    counts = torch.bincount(flat, minlength=codebook_size).double()
    u = counts / counts.sum()
    return torch.exp(-(u * torch.log(u + 1e-7)).sum()).float()


class AttentionQuantizer(nn.Module):
    """One RVQ stage (eqs. 4–6). Official names: ``rvq.layers.s.{codebook, attn.to_q, …, attn.norm_q}``."""

    def __init__(self, cfg: QuantizerConfig):
        super().__init__()
        self.cfg = cfg
        d, k = cfg.width, cfg.codebook_size
        self.codebook = nn.Parameter(torch.zeros(k, d))  # R⁽ˢ⁾, filled from data on the first training batch
        self.to_q = nn.Linear(d, d)
        self.to_k = nn.Linear(d, d)
        self.to_v = nn.Linear(d, d)
        self.norm_q = RMSNorm(d)
        self.norm_k = RMSNorm(d)
        self.register_buffer("initialized", torch.tensor(False))  # persisted: resume keeps the codebook

    # ------------------------------------------------------------------------------------------- init
    @torch.no_grad()
    def init_from_data(self, x: torch.Tensor) -> None:
        """Copy the first K rows of x (N, D) into the codebook (tiling with noise σ = 0.01/√D if N < K)."""
        k, d = self.codebook.shape
        x = x.detach().reshape(-1, d).to(self.codebook.dtype)
        if x.shape[0] < k:
            reps = math.ceil(k / x.shape[0])
            x = x.repeat(reps, 1) + torch.randn(reps * x.shape[0], d, device=x.device) * (0.01 / math.sqrt(d))
        self.codebook.copy_(x[:k])
        if dist.is_available() and dist.is_initialized():
            dist.broadcast(self.codebook.data, src=0)
        self.initialized.fill_(True)

    # ------------------------------------------------------------------------------------------ parts
    def values(self) -> torch.Tensor:
        """𝐕 = R W_V + b (K, D): the vectors indices decode to."""
        return self.to_v(self.codebook)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """(N, D) → (N, K) = RMSNorm(𝐐) RMSNorm(𝐊)ᵀ / √D_k."""
        q = self.norm_q(self.to_q(x))
        keys = self.norm_k(self.to_k(self.codebook))
        return q @ keys.t() / math.sqrt(q.shape[-1])

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """Look up the vectors of indices (…) int64 → (…, D); index −1 gives a zero vector."""
        v = self.values()
        safe = indices.clamp_min(0)
        out = v[safe]
        return out * (indices >= 0).unsqueeze(-1).to(out.dtype)

    # ---------------------------------------------------------------------------------------- forward
    def forward(self, x: torch.Tensor) -> StageOutput:
        """x (N, D) residual vectors → :class:`StageOutput`."""
        if self.training and not bool(self.initialized):
            self.init_from_data(x)
        logits = self.logits(x)  # (N, K)
        soft = logits.softmax(-1)
        indices = logits.argmax(-1)
        v = self.values()  # (K, D)
        z_hard = v[indices]  # A_hard V as a gather
        # straight-through (A_hard − sg(A_soft) + A_soft) V, written as one product: forward value V[idx],
        # gradient to V through the hard choice only and to the logits through A_soft V (as the official code)
        soft_v = soft @ v.detach()
        z_st = z_hard + soft_v - soft_v.detach()
        term_a = fn.mse_loss(z_st, x)  # ‖r̂_soft − r‖² (straight-through, as the code)
        term_b = fn.mse_loss(z_hard.detach(), x)  # ‖sg(r̂) − r‖²: commitment on the residual
        term_c = self.cfg.beta * fn.mse_loss(z_hard, x.detach())  # β‖r̂ − sg(r)‖²: codebook term
        entropy = _entropy_term(logits / self.cfg.entropy_temperature)
        quantized = x + (z_st - x).detach()
        return StageOutput(quantized, indices, term_a + term_b + term_c, entropy)


def _entropy_term(logits: torch.Tensor) -> torch.Tensor:
    """E[H(p)] − H(E[p]) over the rows of ``logits`` (N, K) (eq. 15 inner term, MAGVIT style)."""
    logp = logits.float().log_softmax(-1)
    p = logp.exp()
    sample = -(p * logp).sum(-1).mean()
    mean_p = p.mean(0)
    avg = -(mean_p * torch.log(mean_p + 1e-5)).sum()
    return sample - avg


class ResidualQuantizer(nn.Module):
    """S attention stages on a residual (B, T′, D) (eq. 3); official name ``rvq.layers``."""

    def __init__(self, cfg: QuantizerConfig):
        super().__init__()
        self.cfg = cfg
        self.stages = nn.ModuleList(AttentionQuantizer(cfg) for _ in range(cfg.num_stages))

    @property
    def num_stages(self) -> int:
        """Number of RVQ stages S."""
        return len(self.stages)

    def _draw_active(self) -> int:
        s = self.num_stages
        if self.training and s > 0 and self.cfg.quantize_dropout_prob > 0:
            if float(torch.rand(())) < self.cfg.quantize_dropout_prob:
                lo = min(self.cfg.quantize_dropout_cutoff, s - 1)
                return int(torch.randint(lo, s, ())) + 1
        return s

    def forward(self, residual: torch.Tensor, active: int | None = None) -> RVQOutput:
        """residual r⁽¹⁾ (B, T′, D) → :class:`RVQOutput`.

        ``active`` fixes the number of stages run (default: all, or fewer by quantize dropout in training).
        """
        b, tl, d = residual.shape
        active = self._draw_active() if active is None else max(0, min(int(active), self.num_stages))
        r = residual.reshape(b * tl, d)  # (N = B·T′, D)
        total = torch.zeros_like(r)
        indices = torch.full((self.num_stages, b * tl), -1, dtype=torch.long, device=r.device)
        losses, entropies = [], []
        ppl = torch.full((self.num_stages,), float("nan"))
        for s, stage in enumerate(self.stages[:active]):
            out = stage(r)
            total = total + out.quantized
            r = r - out.quantized.detach()
            indices[s] = out.indices
            losses.append(out.loss)
            entropies.append(out.entropy)
            ppl[s] = perplexity_from_indices(out.indices.detach().cpu(), self.cfg.codebook_size)
        zero = residual.new_zeros(())
        loss = torch.stack(losses).mean() if losses else zero
        entropy = torch.stack(entropies).mean() if entropies else zero
        return RVQOutput(total.reshape(b, tl, d), indices.reshape(self.num_stages, b, tl).transpose(0, 1),
                         loss, entropy, active, ppl)

    def embed(self, indices: torch.Tensor, stages: int | None = None) -> torch.Tensor:
        """Σ_{s < stages} V_s[indices[:, s]]: indices (B, S, T′) → (B, T′, D); −1 entries add nothing."""
        stages = self.num_stages if stages is None else max(0, min(int(stages), self.num_stages))
        b, _, tl = indices.shape
        out = None
        for s in range(stages):
            v = self.stages[s].lookup(indices[:, s])  # (B, T′, D)
            out = v if out is None else out + v
        if out is None:
            out = torch.zeros(b, tl, self.cfg.width, device=indices.device)
        return out
