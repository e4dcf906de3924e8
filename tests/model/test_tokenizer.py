"""The pose-guided RVQ tokenizer and CoMo: shapes, invariants, determinism, checkpoints, overfit."""

from __future__ import annotations

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.model.quantize import QuantizerConfig, ResidualQuantizer
from pgr2m.model.tokenizer import CONFIGS, Tokenizer, TokenizerConfig, tokenizer_config

# codes per category, in category order (official code): 4 angles × 18, 18 distances × 10, then 3-/2-way
SIZES = [18] * 4 + [10] * 18 + [3] * 6 + [3] * 16 + [3] * 9 + [3] * 13 + [2] * 4


def random_pose(b: int, tl: int, seed: int = 0) -> torch.Tensor:
    """A valid multi-hot (B, T′, 392): exactly one active code per category."""
    g = torch.Generator().manual_seed(seed)
    out = torch.zeros(b, tl, sum(SIZES))
    start = 0
    for n in SIZES:
        pick = torch.randint(0, n, (b, tl), generator=g)
        out.scatter_(-1, (start + pick).unsqueeze(-1), 1.0)
        start += n
    return out


def batch(b=3, t=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, t, 263, generator=g), random_pose(b, t // 4, seed)


def tiny(backend="pgr2m", seed=0) -> Tokenizer:
    torch.manual_seed(seed)
    return Tokenizer(tokenizer_config("tiny", backend))


def test_pose_helper_is_valid():
    p = random_pose(2, 5)
    assert p.shape == (2, 5, 392) and torch.all(p.sum(-1) == 70)


@pytest.mark.parametrize("backend", ["pgr2m", "como"])
def test_shapes(backend):
    tok = tiny(backend)
    m, p = batch()
    s = tok.num_stages
    out = tok(m, p)
    assert out.reconstruction.shape == m.shape and out.latent.shape == (3, 8, 32)
    assert out.residual_indices.shape == (3, s, 8) and out.residual_indices.dtype == torch.int64
    assert out.loss.dim() == 0 and torch.isfinite(out.loss)
    codes = tok.eval().encode(m, p)
    assert codes.residual_indices.shape == (3, s, 8)
    assert tok.decode(codes.pose, codes.residual_indices).shape == m.shape
    assert tok.residual_embedding(codes.residual_indices).shape == (3, 8, 32)


def test_como_is_the_same_class_without_encoder_or_stages():
    como = tiny("como")
    assert como.encoder is None and como.num_stages == 0 and len(como.rvq.stages) == 0
    with pytest.raises(InputError, match="num_stages = 0"):
        TokenizerConfig(backend="como", num_stages=2)


def test_paper_config_matches_the_official_parameter_count():
    tok = Tokenizer(CONFIGS["paper"])  # official code: 25,944,327 parameters, by part
    parts = {n: sum(p.numel() for p in getattr(tok, n).parameters())
             for n in ("encoder", "decoder", "pose_encoder", "rvq")}
    assert parts == {"encoder": 9_587_200, "decoder": 9_849_607, "pose_encoder": 200_704, "rvq": 6_306_816}
    w = tok.pose_encoder.codebook.weight.detach()  # asymmetric official init
    assert float(w.min()) >= -1 / 392 and float(w.max()) <= 1 / 512


def test_eval_decode_of_indices_reproduces_the_quantized_latent():
    tok = tiny()
    m, p = batch()
    tok.train()
    tok(m, p, drop_residual=False)  # initialise the codebooks from data
    tok.eval()
    out = tok(m, p)
    assert not out.residual_dropped and bool((out.residual_indices >= 0).all())
    rebuilt = tok.latent(p, out.residual_indices)
    torch.testing.assert_close(rebuilt, out.latent, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(tok.decode(p, out.residual_indices), out.reconstruction, atol=1e-5, rtol=1e-5)
    codes = tok.encode(m, p)
    assert torch.equal(codes.residual_indices, out.residual_indices)


@pytest.mark.parametrize("backend", ["pgr2m", "como"])
def test_edge_tokens_decode_the_codes_held_longer_at_both_ends(backend):
    """edge_tokens = k: the motion of the codes with the first and last held k latent frames longer, the frames
    those make cut off — the same T; in training (forward) as in decode; each row of a batch as alone."""
    from dataclasses import replace

    plain = tiny(backend).eval()
    edged = Tokenizer(replace(plain.config, edge_tokens=2)).eval()
    edged.load_state_dict(plain.state_dict())
    m, p = batch()
    res = plain.encode(m, p).residual_indices if plain.num_stages else None
    out = edged.decode(p, res)
    assert out.shape == m.shape
    held = torch.cat([p[:, :1].expand(-1, 2, -1), p, p[:, -1:].expand(-1, 2, -1)], dim=1)
    held_res = None if res is None else torch.cat([res[..., :1].expand(-1, -1, 2), res,
                                                   res[..., -1:].expand(-1, -1, 2)], dim=-1)
    torch.testing.assert_close(out, plain.decode(held, held_res)[:, 8:-8], atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(edged(m, p, drop_residual=False).reconstruction, out, atol=1e-5, rtol=1e-5)
    one = edged.decode(p[1:2], None if res is None else res[1:2])
    torch.testing.assert_close(one, out[1:2], atol=1e-5, rtol=1e-5)
    with pytest.raises(InputError, match="edge_tokens"):
        replace(plain.config, edge_tokens=-1)


def test_freeze_codes_trains_the_decoder_alone_and_keeps_every_code():
    tok = tiny()
    m, p = batch()
    tok.train()
    tok(m, p, drop_residual=False)                                        # initialise the codebooks
    before = tok.eval().encode(m, p).residual_indices
    frozen = {n: q.detach().clone() for n, q in tok.named_parameters() if not n.startswith("decoder.")}
    tok.freeze_codes()
    tok.train()
    assert tok.training and tok.decoder.training and not tok.rvq.training and not tok.encoder.training
    opt = torch.optim.SGD([q for q in tok.parameters() if q.requires_grad], lr=0.1)
    for _ in range(3):
        opt.zero_grad()
        tok(m, p, drop_residual=False).loss.backward()
        opt.step()
    assert all(torch.equal(q, frozen[n]) for n, q in tok.named_parameters() if n in frozen)
    assert torch.equal(tok.eval().encode(m, p).residual_indices, before)
    assert any(q.grad is not None for n, q in tok.named_parameters() if n.startswith("decoder."))


def test_residual_dropout_removes_exactly_the_residual():
    tok = tiny()
    m, p = batch()
    tok.train()
    full = tok(m, p, drop_residual=False)
    dropped = tok(m, p, drop_residual=True)
    assert dropped.residual_dropped and float(dropped.rvq_loss) == 0.0 and float(dropped.entropy_loss) == 0.0
    torch.testing.assert_close(dropped.latent, tok.pose_latent(p))
    torch.testing.assert_close(dropped.reconstruction, tok.decode(p, None))
    assert not torch.allclose(full.latent, dropped.latent)
    # the knob: 0 stages = pose only, S stages = everything
    tok.eval()
    codes = tok.encode(m, p)
    torch.testing.assert_close(tok.decode(p, codes.residual_indices, stages=0), tok.decode(p, None))
    torch.testing.assert_close(tok.decode(p, codes.residual_indices, stages=tok.num_stages),
                               tok.decode(p, codes.residual_indices))


def test_residual_dropout_rate_follows_tau():
    torch.manual_seed(1)
    cfg = TokenizerConfig(width=16, depth=1, num_stages=1, codebook_size=8, residual_dropout=0.5)
    tok = Tokenizer(cfg).train()
    m, p = batch(b=1, t=8)
    with torch.no_grad():
        drops = sum(tok(m, p).residual_dropped for _ in range(200))
    assert 70 < drops < 130  # binomial(200, 0.5)
    assert not any(tok.eval()(m, p).residual_dropped for _ in range(10))


def test_rvq_gradient_to_the_input_is_the_number_of_active_stages():
    """Reference official code (verified there): ∂ΣR̂/∂r⁽¹⁾ = active stages, everywhere."""
    torch.manual_seed(0)
    cfg = QuantizerConfig(width=8, num_stages=3, codebook_size=4, quantize_dropout_prob=0.0)
    rvq = ResidualQuantizer(cfg)
    x = torch.randn(2, 5, 8, requires_grad=True)
    out = rvq.train()(x)
    out.quantized.sum().backward()
    torch.testing.assert_close(x.grad, torch.full_like(x, 3.0))
    torch.testing.assert_close(out.quantized, rvq.embed(out.indices), atol=1e-5, rtol=1e-5)


def test_quantize_dropout_skips_trailing_stages_with_minus_one():
    torch.manual_seed(0)
    cfg = QuantizerConfig(width=8, num_stages=4, codebook_size=4, quantize_dropout_prob=1.0)
    rvq = ResidualQuantizer(cfg)
    x = torch.randn(2, 5, 8)
    seen = set()
    for _ in range(30):
        out = rvq.train()(x)
        seen.add(out.active)
        assert bool((out.indices[:, out.active:] == -1).all())
        assert bool((out.indices[:, :out.active] >= 0).all())
    assert seen <= {1, 2, 3, 4} and len(seen) > 1
    assert rvq.eval()(x).active == 4


def test_same_seed_same_output():
    m, p = batch()
    outs = []
    for _ in range(2):
        tok = tiny(seed=7).train()
        torch.manual_seed(3)
        outs.append(tok(m, p))
    assert torch.equal(outs[0].reconstruction, outs[1].reconstruction)
    assert torch.equal(outs[0].residual_indices, outs[1].residual_indices)
    assert outs[0].residual_dropped == outs[1].residual_dropped


def test_save_load_same_output_and_no_codebook_reinit(tmp_path):
    from pgr2m.model.checkpoint import save_checkpoint
    from pgr2m.model.config_json import config_to_dict

    tok = tiny().train()
    m, p = batch()
    tok(m, p, drop_residual=False)
    save_checkpoint(tmp_path / "ck", tok, tok.config, "tokenizer")
    back = Tokenizer.from_checkpoint(tmp_path / "ck")
    assert config_to_dict(back.config) == config_to_dict(tok.config)
    tok.eval()
    codes = tok.encode(m, p)
    assert torch.equal(back.encode(m, p).residual_indices, codes.residual_indices)
    assert torch.equal(back.decode(*codes), tok.decode(*codes))
    # resuming training must keep the trained codebook (the official code re-initialised it)
    before = back.rvq.stages[0].codebook.detach().clone()
    back.train()(m * 3 + 1, p, drop_residual=False)
    assert torch.equal(back.rvq.stages[0].codebook, before)


def test_bad_input_names_what_was_expected():
    tok = tiny()
    m, p = batch()
    with pytest.raises(InputError, match="multiple of 4"):
        tok(m[:, :30], p)
    with pytest.raises(InputError, match="263"):
        tok(m[..., :200], p)
    with pytest.raises(InputError, match="392"):
        tok.decode(p[..., :100])
    with pytest.raises(InputError, match="residual indices"):
        tok.decode(p, torch.full((3, 2, 8), 99))
    with pytest.raises(InputError, match="unknown"):
        tokenizer_config("huge")


@pytest.mark.parametrize("backend", ["pgr2m", "como"])
def test_tiny_overfit_loss_falls(backend):
    tok = tiny(backend).train()
    m, p = batch(b=4, t=32, seed=5)
    m = m * 0.5
    opt = torch.optim.AdamW(tok.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        out = tok(m, p, drop_residual=False)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        first = float(out.recon_loss.detach()) if first is None else first
    assert float(out.recon_loss.detach()) < 0.6 * first


def test_stage_matches_the_reference_formulas_and_gradients():
    """The stage loss and pass-through, against a direct transcription of official code (one-hot products)."""
    from torch.nn import functional as fn

    from pgr2m.model.quantize import AttentionQuantizer

    torch.manual_seed(0)
    stage = AttentionQuantizer(QuantizerConfig(width=6, codebook_size=5))
    stage.init_from_data(torch.randn(5, 6))
    x = torch.randn(7, 6, requires_grad=True)
    out = stage(x)
    got = torch.autograd.grad(out.loss + out.quantized.pow(2).sum(), [x, stage.codebook, stage.to_q.weight])

    logits = stage.logits(x)
    soft = logits.softmax(-1)
    hard = fn.one_hot(logits.argmax(-1), 5).float()
    v = stage.to_v(stage.codebook)
    z_st = (hard - soft.detach() + soft) @ v
    z_hard = hard @ v
    loss = fn.mse_loss(z_st, x) + fn.mse_loss(z_hard.detach(), x) + 0.25 * fn.mse_loss(z_hard, x.detach())
    passthrough = x + (z_st - x).detach()
    want = torch.autograd.grad(loss + passthrough.pow(2).sum(), [x, stage.codebook, stage.to_q.weight])
    torch.testing.assert_close(out.loss, loss)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, atol=1e-6, rtol=1e-5)
