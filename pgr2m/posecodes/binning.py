"""Binning raw values into one code per category (official code), for NumPy arrays and torch tensors.

Deterministic unless a ``torch.Generator`` is passed: then each (frame, category) value first gets the
official uniform jitter δ ~ U(−m, m) (m = 5° for angle/relV, 0.05 m otherwise), PoseScript's imitation of
annotator subjectivity that the official parser applies without a seed. Pass a seeded generator for
training-time augmentation; the same seed gives the same bins. The multi-hot layout of the bins is
:mod:`pgr2m.posecodes.multihot`.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from pgr2m.errors import InputError
from pgr2m.posecodes.tables import CATEGORIES, KINDS, NUM_CATEGORIES, KindName

__all__ = ["bin_values", "jitter", "kind_slices"]


@functools.lru_cache(maxsize=1)
def kind_slices() -> tuple[tuple[KindName, slice], ...]:
    """Return the contiguous category range of each kind, in category order."""
    out, start = [], 0
    for kind in KINDS:
        n = sum(1 for c in CATEGORIES if c.kind is kind)
        out.append((kind, slice(start, start + n)))
        start += n
    return tuple(out)


def _thresholds(kind: KindName, like: Any) -> Any:
    """Return the kind's thresholds (n,) in the values' dtype and device, as the official float32 comparison."""
    t = KINDS[kind].thresholds
    if isinstance(like, np.ndarray):
        return np.asarray(t, dtype=like.dtype)
    import torch  # a tensor input: torch is loaded already

    return torch.tensor(t, dtype=like.dtype, device=like.device)


def jitter(values: Any, generator: Any) -> Any:
    """values (..., 70) tensor + δ, δ ~ U(−m, m) per entry with the category's kind noise m (official code)."""
    import torch

    if not isinstance(values, torch.Tensor):
        raise InputError("pose-code jitter draws from a torch.Generator: pass the values as a torch tensor")
    m = torch.tensor([c.spec.noise for c in CATEGORIES], dtype=values.dtype, device=values.device)
    # drawn on the generator's device, so a CPU generator gives the same jitter for CPU and GPU values
    u = torch.rand(values.shape, generator=generator, dtype=values.dtype, device=generator.device)
    u = u.to(values.device)
    return values + (2.0 * u - 1.0) * m


def bin_values(values: Any, generator: Any = None) -> Any:
    """values (..., 70) → bins int64 (..., 70): the smallest i with v <= t_i, else the last bin (NaN too).

    NumPy in, NumPy out; a tensor in, a tensor out — the same bins either way. With ``generator`` (a
    ``torch.Generator``; tensor values only) the official jitter is added first (see :func:`jitter`).
    """
    if values.shape[-1] != NUM_CATEGORIES:
        raise InputError(f"pose-code values must have {NUM_CATEGORIES} categories in the last axis; got "
                         f"shape {tuple(values.shape)}")
    if generator is not None:
        values = jitter(values, generator)
    if isinstance(values, np.ndarray):  # side="left": thr[i-1] < v <= thr[i]; NaN sorts last, into the last bin
        parts = [np.searchsorted(_thresholds(kind, values), values[..., sl], side="left")   # (..., C_kind)
                 for kind, sl in kind_slices()]
        return np.concatenate(parts, axis=-1).astype(np.int64)
    import torch  # a tensor input: torch is loaded already

    parts = []
    for kind, sl in kind_slices():
        v = values[..., sl]                                  # (..., C_kind)
        thr = _thresholds(kind, values)                      # (n,) ascending
        b = torch.bucketize(v.contiguous(), thr, right=False)  # the same rule as NumPy's side="left"
        parts.append(torch.where(torch.isnan(v), torch.full_like(b, len(thr)), b))
    return torch.cat(parts, dim=-1)
