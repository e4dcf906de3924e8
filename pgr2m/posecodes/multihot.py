"""The multi-hot layout of pose codes (official code): bins (..., 70) ↔ multi-hot (..., 392), torch tensors.

Code id = category start + bin (:attr:`pgr2m.posecodes.tables.Category.code_start`); exactly one code per
category is active. The models read and write this layout.
"""

from __future__ import annotations

import functools

import torch

from pgr2m.errors import InputError
from pgr2m.posecodes.tables import CATEGORIES, NUM_CATEGORIES, NUM_CODES

__all__ = ["bins_to_multihot", "multihot_to_bins"]


@functools.lru_cache(maxsize=16)
def _per_category(name: str, device: torch.device) -> torch.Tensor:
    vals = [c.code_start if name == "start" else c.num_bins for c in CATEGORIES]
    return torch.tensor(vals, dtype=torch.int64, device=device)


def bins_to_multihot(bins: torch.Tensor) -> torch.Tensor:
    """bins int (..., 70) → multi-hot bool (..., 392): code id = category start + bin (official code)."""
    bins = torch.as_tensor(bins)
    if bins.shape[-1:] != (NUM_CATEGORIES,) or bins.dtype.is_floating_point or bins.dtype == torch.bool:
        raise InputError(f"pose-code bins must be integers of shape (..., {NUM_CATEGORIES}); got "
                         f"{bins.dtype} {tuple(bins.shape)}")
    bins = bins.long()
    nb = _per_category("bins", bins.device)
    bad = (bins < 0) | (bins >= nb)
    if bad.any():
        idx = bad.nonzero()[0].tolist()
        cat = idx[-1]
        raise InputError(f"pose-code bin {int(bins[tuple(idx)])} at index {tuple(idx)} is out of range for "
                         f"category {cat} ({CATEGORIES[cat].name}), which has bins 0..{int(nb[cat]) - 1}")
    ids = bins + _per_category("start", bins.device)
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
