"""Tokenizer metrics: MPJPE, perplexity (eq. 19), orthogonality (eq. 20), on inputs with known answers."""

from __future__ import annotations

import math

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.metrics import (
    MPJPEMeter,
    PerplexityMeter,
    category_means,
    mpjpe_mm,
    orthogonality,
    pose_codebook_orthogonality,
    stage_perplexity,
)
from pgr2m.posecodes import CATEGORIES


def test_mpjpe_known_values():
    g = torch.Generator().manual_seed(0)
    gt = torch.randn(2, 10, 22, 3, generator=g)
    assert mpjpe_mm(gt, gt) == 0.0
    assert mpjpe_mm(gt + torch.tensor([1.0, 2.0, 3.0]), gt) == pytest.approx(0.0, abs=1e-3)  # root-aligned (mm)
    moved = gt.clone()
    moved[..., 5, 1] += 0.022  # one joint of 22 off by 22 mm → 1 mm mean
    assert mpjpe_mm(moved, gt) == pytest.approx(1.0)
    with pytest.raises(InputError, match="one shape"):
        mpjpe_mm(gt[:, :5], gt)


def test_mpjpe_meter_weights_by_frames():
    gt = torch.zeros(1, 30, 22, 3)
    off = gt.clone()
    off[..., 3, 0] = 0.022  # 1 mm
    m = MPJPEMeter()
    m.update(off[:, :10], gt[:, :10])  # 10 frames at 1 mm
    m.update(gt[:, :30], gt[:, :30])  # 30 frames at 0 mm
    assert m.value == pytest.approx(10 / 40)
    mask = torch.zeros(1, 30, dtype=torch.bool)
    mask[:, :5] = True
    m2 = MPJPEMeter()
    m2.update(off, gt, mask)
    assert m2.frames == 5 and m2.value == pytest.approx(1.0)


def test_perplexity_extremes_and_aggregation():
    k = 8
    uniform = torch.arange(k).repeat(4).reshape(1, 1, -1)  # (B=1, S=1, T′=32)
    assert float(stage_perplexity(uniform, k)[0]) == pytest.approx(k, rel=1e-5)
    single = torch.zeros(1, 1, 16, dtype=torch.long)
    assert float(stage_perplexity(single, k)[0]) == pytest.approx(1.0, rel=1e-5)
    meter = PerplexityMeter(num_stages=2, codebook_size=k)
    meter.update(torch.stack([torch.zeros(16), torch.arange(16) % 4]).long()[None])  # stage 0: code 0
    meter.update(torch.stack([torch.ones(16), torch.arange(16) % 4]).long()[None])  # stage 0: code 1
    res = meter.result()
    # whole set: stage 0 used codes 0 and 1 equally → 2; per batch each batch used one code → 1
    assert res.whole_set.tolist() == pytest.approx([2.0, 4.0], rel=1e-5)
    assert res.per_batch.tolist() == pytest.approx([1.0, 4.0], rel=1e-5)
    assert res.mean_whole_set == pytest.approx(3.0, rel=1e-5) and res.mean_per_batch == pytest.approx(2.5, rel=1e-5)


def test_skipped_stages_do_not_count():
    idx = torch.tensor([[[0, 1, 2, 3], [-1, -1, -1, -1]]])
    ppl = stage_perplexity(idx, 4)
    assert float(ppl[0]) == pytest.approx(4.0, rel=1e-5) and math.isnan(float(ppl[1]))


def test_orthogonality_extremes():
    assert orthogonality(torch.eye(5)) == pytest.approx(0.0)
    assert orthogonality(torch.ones(4, 3)) == pytest.approx(1.0)
    v = torch.tensor([[1.0, 0.0], [1.0, 1.0]])  # cos 45° → cos² = 0.5 for each of the 2 ordered pairs
    assert orthogonality(v) == pytest.approx(0.5)
    with pytest.raises(InputError):
        orthogonality(torch.ones(1, 3))


def test_category_means_and_both_readings():
    book = torch.zeros(392, 70)
    for c in CATEGORIES:
        book[list(c.code_ids), c.index] = 1.0  # every code of a category points along its own axis
    means = category_means(book)
    assert means.shape == (70, 70)
    res = pose_codebook_orthogonality(book)
    assert res.categories == pytest.approx(0.0)
    # codes of one category are parallel: Σ over categories of n(n−1) pairs at cos² = 1, over 392·391
    pairs = sum(len(c.code_ids) * (len(c.code_ids) - 1) for c in CATEGORIES)
    assert res.codes == pytest.approx(pairs / (392 * 391))
