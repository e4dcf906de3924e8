"""Base Transformer: token layout, causal masking, prefix padding, KV cache == recompute, END, seeds, loss."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import (
    BASE_CONFIGS,
    END,
    PAD,
    TOKEN_DIM,
    BaseTransformer,
    base_loss,
    corrupt_rows,
    project_to_codes,
    token_rows,
)
from pgr2m.posecodes import CATEGORIES, NUM_CODES

TINY = BASE_CONFIGS["tiny"]


def _model(seed=0, **kw):
    torch.manual_seed(seed)
    return BaseTransformer(dataclasses.replace(TINY, **kw)).eval()


def _cond(b=2, seed=1, cfg=TINY):
    g = torch.Generator().manual_seed(seed)
    cond = torch.randn(b, cfg.cond_len, cfg.cond_dim, generator=g)
    mask = torch.ones(b, cfg.cond_len, dtype=torch.bool)
    mask[1:, 2:] = False                                   # later texts: a shorter prefix
    return cond, mask


def _random_codes(b, t, seed=2):
    g = torch.Generator().manual_seed(seed)
    return project_to_codes(torch.randn(b, t, NUM_CODES, generator=g)) > 0.5


def _per_category_counts(codes):
    return torch.stack([codes[..., c.code_start: c.code_start + c.num_bins].sum(-1) for c in CATEGORIES], -1)


def test_project_to_codes_is_one_code_per_category():
    codes = _random_codes(3, 5)
    assert codes.shape == (3, 5, NUM_CODES)
    assert torch.all(_per_category_counts(codes) == 1)
    assert torch.all(codes.sum(-1) == 70)
    scores = torch.full((NUM_CODES,), -1.0)
    scores[[5, 36 + 17, 384 + 1]] = 3.0
    out = project_to_codes(scores)
    assert out[5] == 1 and out[53] == 1 and out[385] == 1 and out[0] == 0


def test_token_rows_layout():
    codes = _random_codes(2, 4)
    rows = token_rows(codes, torch.tensor([4, 2]), rows=6)
    assert rows.shape == (2, 6, TOKEN_DIM)
    assert torch.equal(rows[0, :4, :NUM_CODES], codes[0].float())
    assert rows[0, 4, END] == 1 and rows[0, 4].sum() == 1 and rows[0, 5, PAD] == 1
    assert torch.equal(rows[1, :2, :NUM_CODES], codes[1, :2].float())
    assert rows[1, 2, END] == 1 and rows[1, 2].sum() == 1 and torch.all(rows[1, 3:, PAD] == 1)
    with pytest.raises(InputError, match="does not fit"):
        token_rows(codes, torch.tensor([4, 2]), rows=4)


def test_corruption_keeps_valid_rows_and_pkeep_one_is_identity():
    rows = token_rows(_random_codes(2, 4), torch.tensor([4, 3]), rows=6)
    g = torch.Generator().manual_seed(0)
    assert torch.equal(corrupt_rows(rows, 1.0, g), rows)
    noisy = corrupt_rows(rows, 0.5, g)
    assert torch.all(_per_category_counts(noisy[0, :4, :NUM_CODES]) == 1)
    assert torch.all(_per_category_counts(noisy[1, :3, :NUM_CODES]) == 1)
    assert not noisy[0, 4:, :NUM_CODES].any() and not noisy[1, 3:, :NUM_CODES].any()
    assert not torch.equal(noisy, rows)


def test_future_rows_never_change_past_logits():
    model = _model()
    cond, mask = _cond()
    rows = token_rows(_random_codes(2, 8), torch.tensor([8, 8]), rows=TINY.max_tokens + 1)[:, :8]
    base = model(cond, mask, rows)
    assert base.shape == (2, 9, TOKEN_DIM)
    for k in (0, 3, 7):
        changed = rows.clone()
        changed[:, k] = token_rows(_random_codes(2, 1, seed=10 + k), torch.tensor([1, 1]), rows=2)[:, 0]
        out = model(cond, mask, changed)
        assert torch.equal(out[:, : k + 1], base[:, : k + 1])   # outputs ≤ k only see rows < k + 1
        assert not torch.allclose(out[:, k + 1:], base[:, k + 1:])


def test_masked_prefix_rows_are_ignored():
    model = _model()
    cond, mask = _cond()
    rows = token_rows(_random_codes(2, 3), torch.tensor([3, 3]), rows=4)[:, :3]
    other = cond.clone()
    other[1, 2:] = 100.0                                     # masked-out rows of text 1
    assert torch.allclose(model(other, mask, rows)[1], model(cond, mask, rows)[1], atol=1e-6)
    with pytest.raises(InputError, match="condition prefix"):
        model(cond[:, :2], mask[:, :2], rows)


@pytest.mark.parametrize("greedy", [True, False])
def test_cached_sampling_equals_recomputing_the_prefix(greedy):
    model = _model(3)
    cond, mask = _cond(3)
    kw = dict(greedy=greedy, max_tokens=TINY.max_tokens)
    fast = model.sample(cond, mask, use_cache=True, generator=torch.Generator().manual_seed(5), **kw)
    slow = model.sample(cond, mask, use_cache=False, generator=torch.Generator().manual_seed(5), **kw)
    assert torch.equal(fast.lengths, slow.lengths)
    assert torch.equal(fast.codes, slow.codes)
    # and the cached logits equal the full forward pass at every step
    rows = token_rows(fast.codes, fast.lengths, rows=TINY.max_tokens + 1)
    full = model(cond, mask, rows[:, : TINY.max_tokens])
    cache, logits = model.start_cache(cond, mask)
    assert torch.allclose(logits, full[:, 0], atol=1e-5)
    for t in range(4):
        logits = model.step_cache(cache, rows[:, t])
        assert torch.allclose(logits, full[:, t + 1], atol=1e-5)


def test_samples_have_one_code_per_category_and_seeds_repeat():
    model = _model(4)
    cond, mask = _cond(2)
    a = model.sample(cond, mask, greedy=False, generator=torch.Generator().manual_seed(7))
    b = model.sample(cond, mask, greedy=False, generator=torch.Generator().manual_seed(7))
    c = model.sample(cond, mask, greedy=False, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a.codes, b.codes) and torch.equal(a.lengths, b.lengths)
    assert not torch.equal(a.codes, c.codes)
    for i, n in enumerate(a.lengths.tolist()):
        assert torch.all(_per_category_counts(a.codes[i, :n]) == 1)
        assert not a.codes[i, n:].any()


def _force_end(model, logit):
    """Make the END logit a constant: final LN outputs e0, the head maps e0 to ``logit`` on END."""
    with torch.no_grad():
        model.ln_f.weight.zero_()
        model.ln_f.bias.zero_()
        model.ln_f.bias[0] = 1.0
        model.head.weight.zero_()
        model.head.weight[END, 0] = logit
    return model


def test_end_handling():
    cond, mask = _cond(2)
    always = _force_end(_model(), 10.0)
    s = always.sample(cond, mask)
    assert s.lengths.tolist() == [1, 1]                      # END is ignored at step 0 only
    forced = always.sample(cond, mask, lengths=torch.tensor([5, 3]))
    assert forced.lengths.tolist() == [5, 3] and forced.codes.shape[1] == 5
    assert forced.codes[0].sum() == 5 * 70 and forced.codes[1, 3:].sum() == 0
    never = _force_end(_model(), -10.0)
    assert never.sample(cond, mask).lengths.tolist() == [TINY.max_tokens] * 2
    assert never.sample(cond, mask, max_tokens=4).lengths.tolist() == [4, 4]
    with pytest.raises(InputError, match="outside"):
        never.sample(cond, mask, max_tokens=TINY.max_tokens + 1)


def test_loss_counts_rows_up_to_end_only():
    model = _model()
    cond, mask = _cond()
    lengths = torch.tensor([4, 2])
    target = token_rows(_random_codes(2, 4), lengths, rows=TINY.max_tokens + 1)
    logits = model(cond, mask, target[:, :-1])
    loss = base_loss(logits, target, lengths)
    bce = torch.nn.functional.binary_cross_entropy_with_logits
    manual = (bce(logits[0, :5], target[0, :5]) + bce(logits[1, :3], target[1, :3])) / 2
    assert torch.allclose(loss, manual)
    poked = logits.clone()
    poked[1, 3:] += 50.0                                     # rows after END do not count
    assert torch.allclose(base_loss(poked, target, lengths), loss)
    perfect = (target * 2 - 1) * 30.0
    assert base_loss(perfect, target, lengths) < 1e-6


def test_a_few_steps_fit_one_sequence():
    torch.manual_seed(0)
    model = BaseTransformer(TINY)
    cond, mask = _cond(1)
    lengths = torch.tensor([3])
    target = token_rows(_random_codes(1, 3), lengths, rows=TINY.max_tokens + 1)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    for _ in range(150):
        loss = base_loss(model(cond, mask, target[:, :-1]), target, lengths)
        opt.zero_grad()
        loss.backward()
        opt.step()
    s = model.sample(cond, mask)
    assert s.lengths.tolist() == [3]
    assert torch.equal(s.codes[0], target[0, :3, :NUM_CODES] > 0.5)


def test_per_row_generators_make_a_row_independent_of_its_batch():
    model = _model(5)
    cond, mask = _cond(3)
    gens = [torch.Generator().manual_seed(s) for s in (11, 12, 13)]
    batch = model.sample(cond, mask, greedy=False, generator=gens)
    alone = model.sample(cond[1:2], mask[1:2], greedy=False, generator=[torch.Generator().manual_seed(12)])
    n = int(alone.lengths[0])
    assert int(batch.lengths[1]) == n
    assert torch.equal(batch.codes[1, :n], alone.codes[0, :n])


def test_official_state_dict_maps_onto_the_model():
    from pgr2m.interop.official_transformers import official_base_transformer

    cfg = dataclasses.replace(TINY, layers=4, cond_len=12, max_tokens=50, use_keywords=True)
    torch.manual_seed(0)
    ours = BaseTransformer(cfg).eval()
    mine = ours.state_dict()
    official = {"trans_base.pos_embedding.weight": torch.randn(62, cfg.width),            # unused upstream
                "trans_base.pos_embed.embed": ours.pos.reshape(62, 1, cfg.width) + 0.5,  # their own sinusoid
                "trans_head.head.weight": mine["head.weight"]}
    for a, b in (("tok_emb", "trans_base.tok_emb"), ("cond_emb", "trans_base.cond_emb"),
                 ("ln_f", "trans_head.ln_f")):
        for p in ("weight", "bias"):
            official[f"{b}.{p}"] = mine[f"{a}.{p}"]
    for j in range(4):
        stack, i = ("trans_base", j) if j < 2 else ("trans_head", j - 2)
        official[f"{stack}.blocks.{i}.attn.mask"] = torch.tril(torch.ones(1, 1, 62, 62))
        for k, v in mine.items():
            if k.startswith(f"blocks.{j}."):
                official[f"{stack}.blocks.{i}." + k.split(".", 2)[2]] = v
    model = official_base_transformer(official, heads=cfg.heads)
    assert model.config.layers == 4 and model.config.cond_len == 12 and model.config.max_tokens == 50
    cond, mask = torch.randn(2, 12, cfg.cond_dim), torch.ones(2, 12, dtype=torch.bool)
    rows = token_rows(_random_codes(2, 3), torch.tensor([3, 3]), rows=4)[:, :3]
    with torch.no_grad():
        ours.pos = ours.pos + 0.5
        assert torch.allclose(model(cond, mask, rows), ours(cond, mask, rows), atol=1e-6)
    with pytest.raises(InputError, match="official base"):
        official_base_transformer({"x": torch.zeros(1)})


def test_paper_config_has_the_reference_parameter_count():
    with torch.device("meta"):
        model = BaseTransformer(BASE_CONFIGS["paper"])
    n = sum(p.numel() for p in model.parameters())
    # official code: 228,194,304 including two unused/fixed 62 × 1024 position tables we do not train
    assert n + 2 * 62 * 1024 == 228_194_304


@pytest.mark.parametrize("greedy", [True, False])
def test_context_rows_are_fed_as_given_and_sampling_continues_from_them(greedy):
    """``context``: the first C rows are the given codes (cached == recomputed), the rest sampled after them."""
    model = _model(4)
    cond, mask = _cond(2)
    ctx = _random_codes(2, 3, seed=9)
    kw = dict(greedy=greedy, lengths=torch.tensor([8, 6]), context=ctx)
    fast = model.sample(cond, mask, use_cache=True, generator=torch.Generator().manual_seed(5), **kw)
    slow = model.sample(cond, mask, use_cache=False, generator=torch.Generator().manual_seed(5), **kw)
    assert torch.equal(fast.codes, slow.codes) and fast.lengths.tolist() == [8, 6]
    assert torch.equal(fast.codes[:, :3], ctx)
    assert (_per_category_counts(fast.codes[0, 3:]) == 1).all()
    plain = model.sample(cond, mask, greedy=True, lengths=torch.tensor([8, 6]))
    if greedy:              # the continuation depends on the context rows
        assert not torch.equal(plain.codes[:, 3:], fast.codes[:, 3:])
    with pytest.raises(InputError, match="context must be"):
        model.sample(cond, mask, lengths=torch.tensor([3, 3]), context=ctx)
