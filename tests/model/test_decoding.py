"""Incremental decoding fast paths: vectorised per-category codes, KVCache, block_step, the sampler."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import (
    BASE_CONFIGS,
    TOKEN_DIM,
    BaseTransformer,
    category_codes,
    project_to_codes,
)
from pgr2m.model.blocks import Block, KVCache, StepLinear, block_step, causal_attend
from pgr2m.posecodes import CATEGORIES, NUM_CODES

TINY = BASE_CONFIGS["tiny"]


def _loop_codes(scores: torch.Tensor) -> torch.Tensor:
    """Reference: one argmax per category, in a Python loop (B, 70)."""
    return torch.stack([c.code_start + scores[..., c.code_start: c.code_start + c.num_bins].argmax(-1)
                        for c in CATEGORIES], -1)


def test_category_codes_match_a_loop_over_categories_ties_included():
    g = torch.Generator().manual_seed(0)
    for scores in (torch.randn(3, 5, NUM_CODES + 2, generator=g),
                   torch.randint(0, 3, (4, NUM_CODES), generator=g).float(),      # many ties
                   torch.zeros(2, NUM_CODES)):                                    # all tied: the first bin
        assert torch.equal(category_codes(scores), _loop_codes(scores[..., :NUM_CODES]))
        onehot = project_to_codes(scores)
        assert onehot.shape == (*scores.shape[:-1], NUM_CODES)
        assert torch.all(onehot.sum(-1) == len(CATEGORIES))
        picked = onehot.nonzero()[:, -1].view(*scores.shape[:-1], -1)
        assert torch.equal(picked, _loop_codes(scores[..., :NUM_CODES]))


def test_kv_cache_writes_in_place_and_masks_padded_keys():
    cache = KVCache(layers=2, batch=2, heads=2, capacity=5, head_dim=3)
    kv = torch.randn(2, 2, 2, 3, 3)                                     # (B, k/v, H, N, D/H)
    k, v = cache.write(0, kv)
    assert torch.equal(k, kv[:, 0]) and torch.equal(v, kv[:, 1])
    cache.advance(3, torch.tensor([[True, True, True], [True, False, True]]))
    assert cache.length == 3 and cache.valid.tolist() == [[True] * 3, [True, False, True]]
    assert cache.attend(1).shape == (2, 1, 1, 4) and cache.attend(1)[1, 0, 0, 1] == float("-inf")
    k, v = cache.write(1, kv[:, :, :, :2])
    assert k.shape == (2, 2, 5, 3) and torch.equal(k[:, :, 3:], kv[:, 0, :, :2])
    with pytest.raises(ValueError, match="full"):
        cache.write(1, kv)


@pytest.mark.parametrize("batch", [1, 3])
def test_block_step_equals_the_block_forward_on_one_token(batch):
    torch.manual_seed(0)
    block = Block(32, 4, 4, 0.0).eval()
    g = torch.Generator().manual_seed(1)
    prefix, x = torch.randn(batch, 5, 32, generator=g), torch.randn(batch, 32, generator=g)
    valid = torch.ones(batch, 5, dtype=torch.bool)
    valid[1:, 3:] = False
    caches = [KVCache(1, batch, 4, 8, 8) for _ in range(2)]
    with torch.no_grad():
        for cache in caches:
            block(prefix, causal_attend(5, 5, valid), cache, 0)
            cache.advance(5, valid)
        fast = block_step(x, block.step_weights(), caches[0], 0, caches[0].attend(1))
        slow = block(x[:, None], caches[1].attend(1), caches[1], 0)[:, 0]
    if batch == 1:      # one row: NumPy's matrix-vector product (StepLinear), another summation order
        torch.testing.assert_close(fast, slow, rtol=0, atol=1e-5)
        torch.testing.assert_close(caches[0].kv[0], caches[1].kv[0], rtol=0, atol=1e-5)
    else:
        assert torch.equal(fast, slow)
        assert torch.equal(caches[0].kv[0], caches[1].kv[0])


def test_step_linear_is_f_linear_and_shares_the_weights_memory():
    g = torch.Generator().manual_seed(3)
    w, b = torch.randn(7, 5, generator=g, requires_grad=True), torch.randn(7, generator=g)
    lin = StepLinear.of(w, b)
    assert lin.host is not None and lin.host.ctypes.data == w.data_ptr()        # a view, not a copy
    with torch.no_grad():
        for x in (torch.randn(1, 5, generator=g), torch.randn(4, 5, generator=g)):
            y = lin(x)
            assert y.shape == (x.shape[0], 7) and y.dtype == torch.float32
            torch.testing.assert_close(y, F.linear(x, w, b), rtol=0, atol=1e-6)
        w.mul_(2.0)                                                              # in place: seen by the view
        torch.testing.assert_close(lin(x[:1]), F.linear(x[:1], w, b), rtol=0, atol=1e-6)
    assert StepLinear.of(w.double()).host is None                                # not float32: torch's path
    assert StepLinear.of(w.t()).host is None                                     # not contiguous
    assert torch.equal(StepLinear.of(w.detach().double())(x.double()), F.linear(x.double(), w.double()))


def _small(seed=0):
    torch.manual_seed(seed)
    return BaseTransformer(dataclasses.replace(BASE_CONFIGS["small"], max_tokens=10)).eval()


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("greedy", [True, False])
def test_small_model_cached_sampling_equals_recomputing(batch, greedy):
    model = _small()
    c = model.config
    g = torch.Generator().manual_seed(2)
    cond = torch.randn(batch, c.cond_len, c.cond_dim, generator=g)
    mask = torch.ones(batch, c.cond_len, dtype=torch.bool)
    mask[1:, 4:] = False
    for kw in ({}, {"lengths": torch.arange(batch) + c.max_tokens - batch + 1}):
        out = [model.sample(cond, mask, greedy=greedy, use_cache=cache, temperature=0.7,
                            generator=[torch.Generator().manual_seed(9 + i) for i in range(batch)], **kw)
               for cache in (True, False)]
        assert torch.equal(out[0].codes, out[1].codes) and torch.equal(out[0].lengths, out[1].lengths)


def _cached_logits(model, cond, mask, rows):
    """Logits (B, t + 1, 394) of the prefix then each of ``rows`` (B, t, 394) through the KV cache."""
    cache, first = model.start_cache(cond, mask)
    return torch.stack([first] + [model.step_cache(cache, rows[:, i]) for i in range(rows.shape[1])], 1)


def test_step_weights_follow_parameter_changes_and_outputs_are_ordinary_tensors():
    model = BaseTransformer(TINY).train()
    cond = torch.randn(2, TINY.cond_len, TINY.cond_dim, generator=torch.Generator().manual_seed(3))
    mask = torch.ones(2, TINY.cond_len, dtype=torch.bool)
    s = model.sample(cond, mask, max_tokens=6)
    assert model.training                                   # the mode is restored
    assert not s.codes.is_inference() and not s.lengths.is_inference()
    model.eval()
    rows = torch.zeros(2, 3, TOKEN_DIM)
    g = torch.Generator().manual_seed(4)
    rows[..., :NUM_CODES] = project_to_codes(torch.randn(2, 3, NUM_CODES, generator=g))
    before = _cached_logits(model, cond, mask, rows)
    with torch.no_grad():
        model.blocks[0].attn.value.weight.mul_(30.0)         # in place: the fused query/key/value is remade
        full = model(cond, mask, rows)
    after = _cached_logits(model, cond, mask, rows)
    assert not torch.allclose(before, full, atol=1e-3) and torch.allclose(after, full, atol=1e-5)
    model.load_state_dict(BaseTransformer(TINY).state_dict())   # replaced values: remade as well
    with torch.no_grad():
        full = model(cond, mask, rows)
    assert torch.allclose(_cached_logits(model, cond, mask, rows), full, atol=1e-5)


@pytest.mark.parametrize("greedy", [True, False])
def test_guided_sampling_cached_equals_recomputing_and_batch_equals_single(greedy):
    model = _small()
    c = model.config
    g = torch.Generator().manual_seed(5)
    cond = torch.randn(3, c.cond_len, c.cond_dim, generator=g)
    mask = torch.ones(3, c.cond_len, dtype=torch.bool)
    mask[1, 5:] = False
    gens = lambda: [torch.Generator().manual_seed(i) for i in range(3)]  # noqa: E731
    kw = dict(lengths=torch.tensor([6, 6, 6]), greedy=greedy, guidance=2.0)
    fast = model.sample(cond, mask, generator=gens(), use_cache=True, **kw)
    slow = model.sample(cond, mask, generator=gens(), use_cache=False, **kw)
    assert torch.equal(fast.codes, slow.codes) and fast.codes.shape == (3, 6, NUM_CODES)
    one = model.sample(cond[1:2], mask[1:2], generator=gens()[1:2], lengths=torch.tensor([6]), greedy=greedy,
                       guidance=2.0)
    assert torch.equal(one.codes[0], fast.codes[1])
    plain = model.sample(cond, mask, generator=gens(), **{**kw, "guidance": 1.0})
    assert not torch.equal(plain.codes, fast.codes)                     # guidance changes the draw
    with pytest.raises(InputError, match="guidance"):
        model.sample(cond, mask, guidance=0.0)


def test_condition_dropout_and_the_null_condition():
    from pgr2m.model.base_transformer import drop_conditions, null_condition

    cond, mask = torch.randn(4, 5, 8), torch.ones(4, 5, dtype=torch.bool)
    null, null_mask = null_condition(cond, mask)
    assert torch.equal(null, torch.zeros_like(cond)) and null_mask.tolist() == [[True] + [False] * 4] * 4
    assert drop_conditions(cond, mask, 0.0) == (cond, mask)
    dropped, dmask = drop_conditions(cond, mask, 0.5, torch.Generator().manual_seed(0))
    gone = (dropped == 0).all(-1).all(-1)
    assert 0 < int(gone.sum()) < 4 and torch.equal(dmask[gone], null_mask[gone])
    assert torch.equal(dropped[~gone], cond[~gone]) and torch.equal(dmask[~gone], mask[~gone])
