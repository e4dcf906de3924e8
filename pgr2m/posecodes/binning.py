"""Binning raw values into one code per category, and the multi-hot layout (official code).

Deterministic unless a ``torch.Generator`` is passed: then each (frame, category) value first gets the
official uniform jitter δ ~ U(−m, m) (m = 5° for angle/relV, 0.05 m otherwise), PoseScript's imitation of
annotator subjectivity that the official parser applies without a seed. Pass a seeded generator for
training-time augmentation; the same seed gives the same bins.
"""

from __future__ import annotations

import functools

import torch

from pgr2m.errors import InputError
from pgr2m.posecodes.tables import CATEGORIES, KINDS, NUM_CATEGORIES, NUM_CODES, KindName

__all__ = ["bin_values", "jitter", "bins_to_multihot", "multihot_to_bins", "kind_slices"]


@functools.lru_cache(maxsize=1)
def kind_slices() -> tuple[tuple[KindName, slice], ...]:
    """Return the contiguous category range of each kind, in category order."""
    out, start = [], 0
    for kind in KINDS:
        n = sum(1 for c in CATEGORIES if c.kind is kind)
        out.append((kind, slice(start, start + n)))
        start += n
    return tuple(out)


@functools.lru_cache(maxsize=16)
def _per_category(name: str, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    if name == "noise":
        vals = [c.spec.noise for c in CATEGORIES]
    elif name == "start":
        return torch.tensor([c.code_start for c in CATEGORIES], dtype=torch.int64, device=device)
    elif name == "bins":
        return torch.tensor([c.num_bins for c in CATEGORIES], dtype=torch.int64, device=device)
    else:
        raise KeyError(name)
    return torch.tensor(vals, dtype=dtype, device=device)


@functools.lru_cache(maxsize=32)
def _thresholds(kind: KindName, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    # compared in the values' dtype, like the official float32 comparison (official code)
    return torch.tensor(KINDS[kind].thresholds, dtype=dtype, device=device)


def jitter(values: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """values (..., 70) + δ, δ ~ U(−m, m) per entry with the category's kind noise m (official code)."""
    m = _per_category("noise", values.dtype, values.device)
    # drawn on the generator's device, so a CPU generator gives the same jitter for CPU and GPU values
    u = torch.rand(values.shape, generator=generator, dtype=values.dtype, device=generator.device)
    u = u.to(values.device)
    return values + (2.0 * u - 1.0) * m


def bin_values(values: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """values (..., 70) → bins int64 (..., 70): the smallest i with v <= t_i, else the last bin (NaN too).

    With ``generator`` the official jitter is added first (see :func:`jitter`).
    """
    if values.shape[-1] != NUM_CATEGORIES:
        raise InputError(f"pose-code values must have {NUM_CATEGORIES} categories in the last axis; got "
                         f"shape {tuple(values.shape)}")
    if generator is not None:
        values = jitter(values, generator)
    parts = []
    for kind, sl in kind_slices():
        v = values[..., sl].contiguous()
        thr = _thresholds(kind, values.dtype, values.device)
        b = torch.bucketize(v, thr, right=False)  # thr[i-1] < v <= thr[i]
        parts.append(torch.where(torch.isnan(v), torch.full_like(b, len(thr)), b))
    return torch.cat(parts, dim=-1)


def bins_to_multihot(bins: torch.Tensor) -> torch.Tensor:
    """bins int (..., 70) → multi-hot bool (..., 392): code id = category start + bin (official code)."""
    bins = torch.as_tensor(bins)
    if bins.shape[-1:] != (NUM_CATEGORIES,) or bins.dtype.is_floating_point or bins.dtype == torch.bool:
        raise InputError(f"pose-code bins must be integers of shape (..., {NUM_CATEGORIES}); got "
                         f"{bins.dtype} {tuple(bins.shape)}")
    bins = bins.long()
    nb = _per_category("bins", torch.int64, bins.device)
    bad = (bins < 0) | (bins >= nb)
    if bad.any():
        idx = bad.nonzero()[0].tolist()
        cat = idx[-1]
        raise InputError(f"pose-code bin {int(bins[tuple(idx)])} at index {tuple(idx)} is out of range for "
                         f"category {cat} ({CATEGORIES[cat].name}), which has bins 0..{int(nb[cat]) - 1}")
    ids = bins + _per_category("start", torch.int64, bins.device)
    out = torch.zeros(bins.shape[:-1] + (NUM_CODES,), dtype=torch.bool, device=bins.device)
    return out.scatter_(-1, ids, True)


def multihot_to_bins(multihot: torch.Tensor) -> torch.Tensor:
    """multi-hot (..., 392) bool or 0/1 → bins int64 (..., 70); exactly one active code per category.

    Extra END/PAD columns (394-wide transformer rows) are not accepted: slice them off first.
    """
    mh = torch.as_tensor(multihot)
    if mh.shape[-1:] != (NUM_CODES,):
        raise InputError(f"pose-code multi-hot must have {NUM_CODES} codes in the last axis; got shape "
                         f"{tuple(mh.shape)} (drop END/PAD columns of 394-wide rows first)")
    on = (mh != 0).to(torch.int64)
    cat = _per_code("category", on.device)  # (392,) category of each code
    local = _per_code("bin", on.device)  # (392,) bin of each code within its category
    shape = on.shape[:-1] + (NUM_CATEGORIES,)
    count = torch.zeros(shape, dtype=torch.int64, device=on.device).index_add_(-1, cat, on)
    if (count != 1).any():
        where = (count != 1).nonzero()[0].tolist()
        c = CATEGORIES[where[-1]]
        raise InputError(f"pose-code multi-hot has {int(count[tuple(where)])} active codes in category "
                         f"{c.index} ({c.name}) at index {tuple(where[:-1])}; expected exactly one")
    return torch.zeros(shape, dtype=torch.int64, device=on.device).index_add_(-1, cat, on * local)


@functools.lru_cache(maxsize=8)
def _per_code(name: str, device: torch.device) -> torch.Tensor:
    vals = [(c.index if name == "category" else b) for c in CATEGORIES for b in range(c.num_bins)]
    return torch.tensor(vals, dtype=torch.int64, device=device)
