"""Refine Transformer: stage sampling, stage history, bidirectional + padding masks, tying, keep, fitting."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import BASE_CONFIGS, BaseTransformer, project_to_codes
from pgr2m.model.refine_transformer import (
    REFINE_CONFIGS,
    RefineTransformer,
    refine_loss,
    sample_training_stages,
    stage_probabilities,
)
from pgr2m.posecodes import NUM_CODES

TINY = dataclasses.replace(REFINE_CONFIGS["tiny"], num_stages=3)


def _model(seed=0, cfg=TINY):
    torch.manual_seed(seed)
    return RefineTransformer(cfg).eval()


def _inputs(b=2, t=6, seed=1, cfg=TINY):
    g = torch.Generator().manual_seed(seed)
    cond = torch.randn(b, cfg.cond_len, cfg.cond_dim, generator=g)
    mask = torch.ones(b, cfg.cond_len, dtype=torch.bool)
    pose = project_to_codes(torch.randn(b, t, NUM_CODES, generator=g)) > 0.5
    residual = torch.randint(0, cfg.codebook_size, (b, cfg.num_stages, t), generator=g)
    lengths = torch.tensor([t] + [t - 2] * (b - 1))
    return cond, mask, pose, residual, lengths


def test_stage_probabilities_match_the_reference_and_the_sampler():
    p = stage_probabilities(6)
    assert torch.allclose(p, torch.tensor([0.287, 0.219, 0.160, 0.139, 0.130, 0.064], dtype=torch.float64),
                          atol=6e-4)
    assert abs(float(p.sum()) - 1.0) < 1e-12
    s = sample_training_stages(200_000, 6, torch.Generator().manual_seed(0))
    freq = torch.bincount(s, minlength=6).double() / s.numel()
    assert torch.allclose(freq, p, atol=4e-3)
    assert stage_probabilities(1).tolist() == [1.0]


def test_stage_s_reads_only_earlier_stages():
    model = _model()
    cond, mask, pose, residual, lengths = _inputs()
    stage = torch.tensor([1, 1])
    base = model(cond, mask, pose, residual, stage, lengths)
    assert base.shape == (2, 6, TINY.codebook_size)
    later = residual.clone()
    later[:, 1:] = (later[:, 1:] + 1) % TINY.codebook_size          # stages ≥ 1 are not inputs of stage 1
    assert torch.equal(model(cond, mask, pose, later, stage, lengths), base)
    earlier = residual.clone()
    earlier[:, 0] = (earlier[:, 0] + 1) % TINY.codebook_size
    assert not torch.allclose(model(cond, mask, pose, earlier, stage, lengths), base)
    assert torch.equal(model(cond, mask, pose, earlier, torch.tensor([0, 0]), lengths),
                       model(cond, mask, pose, residual, torch.tensor([0, 0]), lengths))


def test_bidirectional_but_padding_is_invisible():
    model = _model()
    cond, mask, pose, residual, lengths = _inputs()
    stage = torch.tensor([2, 2])
    base = model(cond, mask, pose, residual, stage, lengths)
    late = pose.clone()
    late[:, 3] = project_to_codes(torch.randn(2, NUM_CODES)) > 0.5
    moved = model(cond, mask, late, residual, stage, lengths)
    assert not torch.allclose(moved[:, :3], base[:, :3])           # a later token changes earlier outputs
    pad = pose.clone()
    pad[1, 4:] = ~pad[1, 4:]                                        # sample 1 has 4 valid tokens
    out = model(cond, mask, pad, residual, stage, lengths)
    assert torch.allclose(out[1, :4], base[1, :4], atol=1e-6)


def test_output_uses_the_tied_tables():
    model = _model()
    names = [n for n, _ in model.named_parameters()]
    assert "codes" in names and not any("head" in n for n in names)
    cond, mask, pose, residual, lengths = _inputs()
    stage = torch.tensor([0, 0])
    base = model(cond, mask, pose, residual, stage, lengths)
    with torch.no_grad():
        model.codes[0, 3] += 1.0                                    # a stage-0 code row: its logit moves
    out = model(cond, mask, pose, residual, stage, lengths)
    assert not torch.allclose(out[..., 3], base[..., 3])
    assert torch.allclose(out[..., :3], base[..., :3])


def test_predict_keep_padding_and_seeds():
    model = _model()
    cond, mask, pose, residual, lengths = _inputs()
    a = model.predict(cond, mask, pose, lengths)
    assert a.shape == (2, TINY.num_stages, 6) and a.dtype == torch.long
    assert torch.all(a[1, :, 4:] == 0)
    keep_mask = torch.zeros(2, 6, dtype=torch.bool)
    keep_mask[:, :2] = True
    kept = model.predict(cond, mask, pose, lengths, keep=residual, keep_mask=keep_mask)
    assert torch.equal(kept[:, :, :2], residual[:, :, :2])
    s1 = model.predict(cond, mask, pose, lengths, greedy=False, generator=torch.Generator().manual_seed(3))
    s2 = model.predict(cond, mask, pose, lengths, greedy=False, generator=torch.Generator().manual_seed(3))
    assert torch.equal(s1, s2)
    with pytest.raises(InputError, match="stage indices"):
        model(cond, mask, pose, residual, torch.tensor([0, 3]), lengths)


def test_pose_embedding_copied_from_the_base_model_and_frozen():
    base = BaseTransformer(dataclasses.replace(BASE_CONFIGS["tiny"], width=TINY.width))
    model = _model()
    model.init_pose_embedding(base)
    assert torch.equal(model.pose_emb.weight, base.tok_emb.weight)
    assert not model.pose_emb.weight.requires_grad
    with pytest.raises(InputError, match="width"):
        _model(cfg=dataclasses.replace(TINY, width=48, heads=2)).init_pose_embedding(base)


def test_training_steps_fit_one_sample():
    torch.manual_seed(0)
    model = RefineTransformer(TINY)
    cond, mask, pose, residual, lengths = _inputs(b=1, t=5)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(120):
        stage = sample_training_stages(1, TINY.num_stages, g)
        logits = model.train()(cond, mask, pose, residual, stage, lengths)
        loss = refine_loss(logits, residual[torch.arange(1), stage], lengths)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert torch.equal(model.predict(cond, mask, pose, lengths), residual)


def test_official_state_dict_maps_onto_the_model():
    from pgr2m.interop.official_transformers import official_refine_transformer

    cfg = dataclasses.replace(TINY, cond_len=12, use_keywords=True)
    torch.manual_seed(0)
    ours = RefineTransformer(cfg).eval()
    mine = ours.state_dict()
    s, k, d = mine["codes"].shape
    table = torch.cat([mine["codes"], torch.randn(s, 2, d)], 1)                 # + 2 spare classes
    pe = torch.cat([ours.pos, torch.randn(12, d)]).reshape(-1, 1, d)
    official = {"embed_proj_shared_weight": table, "proc_in.token_embed_weight": table,
                "proc_out.output_proj_weight": table, "proc_in.token_embed_weight_": torch.randn(1, k + 2, d),
                "proc_in.pos_embed.embed": pe}
    for a, b in (("cond_emb", "cond_emb"), ("pose_emb", "pose_tok_emb"), ("stage_emb", "quant_emb")):
        for p in ("weight", "bias"):
            official[f"proc_in.{b}.{p}"] = official[f"trans_base.proc_in.{b}.{p}"] = mine[f"{a}.{p}"]
    for key, v in mine.items():
        if key.startswith("blocks."):
            official["trans_base." + key] = v
    model = official_refine_transformer(official, heads=cfg.heads)
    assert (model.config.num_stages, model.config.codebook_size, model.config.layers) == (s, k, cfg.layers)
    cond, mask, pose, residual, lengths = _inputs(cfg=cfg)
    stage = torch.tensor([1, 0])
    with torch.no_grad():
        assert torch.allclose(model(cond, mask, pose, residual, stage, lengths),
                              ours(cond, mask, pose, residual, stage, lengths), atol=1e-6)


def _predict_by_forward(model, cond, mask, pose, lengths, greedy, generator, guidance=1.0):
    """The stage loop over the full :meth:`RefineTransformer.forward` (what ``predict`` did before it shared work
    across stages): the reference the faster passes must agree with. ``guidance`` ≠ 1: u + g · (c − u), u from
    separate forward passes on the null condition."""
    from pgr2m.model.base_transformer import gumbel_noise, null_condition

    c = model.config
    b, t = pose.shape[:2]
    valid = torch.arange(t).unsqueeze(0) < lengths.view(-1, 1)
    residual = torch.zeros(b, c.num_stages, t, dtype=torch.long)
    with torch.no_grad():
        for s in range(c.num_stages):
            logits = model(cond, mask, pose, residual, torch.full((b,), s), lengths).float()
            if guidance != 1.0:
                null, null_mask = null_condition(cond, mask)
                u = model(null, null_mask, pose, residual, torch.full((b,), s), lengths).float()
                logits = u + guidance * (logits - u)
            if greedy:
                pick = logits.argmax(-1)
            else:
                noise = gumbel_noise((b, c.max_tokens, c.codebook_size), generator, logits.device)[:, :t]
                pick = (logits + noise).argmax(-1)
            residual[:, s] = pick * valid
    return residual


@pytest.mark.parametrize("guidance", [1.0, 2.5])
@pytest.mark.parametrize("greedy", [True, False])
def test_predict_gives_the_codes_of_stage_by_stage_full_passes(greedy, guidance):
    """Also when guided: the shared passes over 2B rows equal separate full passes with the null condition."""
    cfg = dataclasses.replace(REFINE_CONFIGS["small"], cond_dim=32, cond_len=8, num_stages=4, codebook_size=64)
    model = _model(2, cfg)
    b, t = 5, 20
    cond, _, pose, _, _ = _inputs(b, t, seed=4, cfg=cfg)
    mask = torch.zeros(b, cfg.cond_len, dtype=torch.bool)      # padded prefixes: columns 5..7 unused by anyone
    for i, n in enumerate((1, 3, 5, 2, 4)):
        mask[i, :n] = True
    lengths = torch.tensor([20, 13, 20, 7, 1])
    gens = lambda: [torch.Generator().manual_seed(10 + i) for i in range(b)]  # noqa: E731
    fast = model.predict(cond, mask, pose, lengths, greedy=greedy, generator=gens(), guidance=guidance)
    slow = _predict_by_forward(model, cond, mask, pose, lengths, greedy, gens(), guidance)
    assert torch.equal(fast, slow)
    assert len(torch.unique(fast[lengths == 20])) > 10            # real, varied predictions


def test_guidance_changes_the_codes_and_refuses_bad_scales():
    cfg = dataclasses.replace(REFINE_CONFIGS["small"], cond_dim=32, cond_len=8, num_stages=4, codebook_size=64)
    model = _model(3, cfg)
    cond, mask, pose, _, lengths = _inputs(3, 12, seed=5, cfg=cfg)
    gens = lambda: [torch.Generator().manual_seed(20 + i) for i in range(3)]  # noqa: E731
    plain = model.predict(cond, mask, pose, lengths, greedy=False, generator=gens())
    assert torch.equal(plain, model.predict(cond, mask, pose, lengths, greedy=False, generator=gens(), guidance=1.0))
    assert not torch.equal(plain, model.predict(cond, mask, pose, lengths, greedy=False, generator=gens(),
                                                guidance=2.5))
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="guidance"):
            model.predict(cond, mask, pose, lengths, guidance=bad)
