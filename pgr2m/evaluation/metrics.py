"""Tokenizer metrics (paper Sec. IV-C; official code).

They are reconstruction MPJPE, residual-codebook perplexity (eq. 19) and pose-codebook orthogonality (eq. 20).

* MPJPE: per frame, both skeletons root-aligned (joint 0 subtracted), mean L2 over joints; summed over frames
  and divided by the total frame count; reported in millimetres.
* Perplexity: per stage, exp(−Σ u log(u + 1e-7)) of the histogram u of selected indices, averaged over stages
  (eq. 19). The paper does not say whether Table II used one whole-set histogram or the mean of per-batch
  values (official code): :class:`PerplexityMeter` reports both.
* Orthogonality: Σ_{i≠j} ⟨ĉ_i, ĉ_j⟩² / (N(N−1)) over L2-normalised vectors = ‖G − I‖²_F / (N(N−1)). The
  paper's N = 70 reads as the 70 category means (the official group routine); it could also mean the 392
  codes, so both are computed (official code).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from pgr2m.errors import InputError

__all__ = ["mpjpe_mm", "MPJPEMeter", "stage_perplexity", "PerplexityMeter", "PerplexityResult",
           "orthogonality", "category_means", "PoseOrthogonality", "pose_codebook_orthogonality"]


# --------------------------------------------------------------------------------------------- MPJPE

def _frame_errors(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(…, T, J, 3) × 2 → (…, T) root-aligned mean joint error in metres."""
    if pred.shape != target.shape or pred.shape[-1] != 3 or pred.dim() < 3:
        raise InputError(f"MPJPE needs two (…, T, J, 3) joint arrays of one shape, got {tuple(pred.shape)} "
                         f"and {tuple(target.shape)}")
    p = pred - pred[..., :1, :]
    t = target - target[..., :1, :]
    return (p - t).norm(dim=-1).mean(-1)


def mpjpe_mm(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Root-aligned mean per-joint position error in millimetres over all frames of (…, T, J, 3) metres."""
    return float(_frame_errors(pred.double(), target.double()).mean()) * 1000.0


class MPJPEMeter:
    """Accumulates frame errors over clips of different lengths: Σ frame errors / Σ frames (mm)."""

    def __init__(self) -> None:
        self.total = 0.0
        self.frames = 0

    def update(self, pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """``mask`` (…, T) bool marks the valid frames (padding excluded)."""
        err = _frame_errors(pred.double(), target.double())
        if mask is not None:
            err = err[mask.to(torch.bool)]
        self.total += float(err.sum())
        self.frames += int(err.numel())

    @property
    def value(self) -> float:
        """MPJPE so far in millimetres (NaN before any frame)."""
        return self.total / self.frames * 1000.0 if self.frames else float("nan")


# ---------------------------------------------------------------------------------------- perplexity

def _histograms(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """Count the indices (B, S, T′) (−1 = none) per stage → counts (S, K) float64."""
    if indices.dim() != 3:
        raise InputError(f"residual indices must be (B, S, T′), got {tuple(indices.shape)}")
    if bool((indices >= codebook_size).any()):
        raise InputError(f"residual indices exceed the codebook size {codebook_size}")
    s = indices.shape[1]
    flat = indices.transpose(0, 1).reshape(s, -1).cpu()
    out = torch.zeros(s, codebook_size, dtype=torch.float64)
    for i in range(s):
        row = flat[i][flat[i] >= 0]
        out[i] = torch.bincount(row, minlength=codebook_size).double()
    return out


def _perplexity(counts: torch.Tensor) -> torch.Tensor:
    """Compute exp(−Σ u log(u + 1e-7)) per stage: counts (S, K) → (S,); NaN for a stage that never ran."""
    tot = counts.sum(-1, keepdim=True)
    u = counts / tot.clamp_min(1)
    ppl = torch.exp(-(u * torch.log(u + 1e-7)).sum(-1))
    return torch.where(tot.squeeze(-1) > 0, ppl, torch.full_like(ppl, float("nan")))


def stage_perplexity(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """Per-stage perplexity (S,) of indices (B, S, T′); eq. 19 is its mean."""
    return _perplexity(_histograms(indices, codebook_size))


class PerplexityResult(NamedTuple):
    """Perplexities per stage and their mean over stages (eq. 19).

    ``whole_set`` (S,) from one histogram over everything; ``per_batch`` (S,) mean of per-batch values;
    ``mean_whole_set`` / ``mean_per_batch`` eq. 19 (the average over stages)."""

    whole_set: torch.Tensor
    per_batch: torch.Tensor
    mean_whole_set: float
    mean_per_batch: float


class PerplexityMeter:
    """Accumulates residual indices per batch: one whole-set histogram and per-batch perplexities."""

    def __init__(self, num_stages: int, codebook_size: int) -> None:
        self.k = codebook_size
        self.counts = torch.zeros(num_stages, codebook_size, dtype=torch.float64)
        self.batch_values: list[torch.Tensor] = []

    def update(self, indices: torch.Tensor) -> None:
        """Add one batch's indices (B, S, T′)."""
        counts = _histograms(indices, self.k)
        self.counts += counts
        self.batch_values.append(_perplexity(counts))

    def result(self) -> PerplexityResult:
        """Return the perplexities so far."""
        whole = _perplexity(self.counts)
        if self.batch_values:
            per_batch = torch.stack(self.batch_values).nanmean(0)
        else:
            per_batch = torch.full_like(whole, float("nan"))
        def mean(v: torch.Tensor) -> float:
            return float(v.nanmean()) if v.numel() and bool(torch.isfinite(v).any()) else float("nan")
        return PerplexityResult(whole.float(), per_batch.float(), mean(whole), mean(per_batch))


# -------------------------------------------------------------------------------------- orthogonality

def orthogonality(vectors: torch.Tensor) -> float:
    """Compute Σ_{i≠j} ⟨v_i/‖v_i‖, v_j/‖v_j‖⟩² / (N(N−1)) for vectors (N, D), N ≥ 2 (eq. 20).

    0 = orthogonal, 1 = parallel.
    """
    if vectors.dim() != 2 or vectors.shape[0] < 2:
        raise InputError(f"orthogonality needs (N ≥ 2, D) vectors, got {tuple(vectors.shape)}")
    v = vectors.double()
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    g = v @ v.t()
    n = v.shape[0]
    off = g - torch.eye(n, dtype=g.dtype)
    return float((off ** 2).sum() / (n * (n - 1)))


def category_means(codebook: torch.Tensor) -> torch.Tensor:
    """(392, D) pose codebook → (70, D) the mean code vector of each category (official code)."""
    from pgr2m.posecodes import CATEGORIES, NUM_CODES

    if codebook.dim() != 2 or codebook.shape[0] != NUM_CODES:
        raise InputError(f"the pose codebook must be ({NUM_CODES}, D), got {tuple(codebook.shape)}")
    return torch.stack([codebook[list(c.code_ids)].mean(0) for c in CATEGORIES])


class PoseOrthogonality(NamedTuple):
    """Eq. 20 over the C = 70 category means and over the P = 392 individual codes.

    ``categories`` is the reading the official code supports; ``codes`` the other.
    """

    categories: float
    codes: float


def pose_codebook_orthogonality(codebook: torch.Tensor) -> PoseOrthogonality:
    """Compute eq. 20 of the pose codebook (P, D) over its category means and over its codes."""
    codebook = codebook.detach().cpu()
    return PoseOrthogonality(orthogonality(category_means(codebook)), orthogonality(codebook))
