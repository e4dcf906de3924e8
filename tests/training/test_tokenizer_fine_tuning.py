"""What the tokenizer trains on and from: the root-feature loss weight, class-balanced windows, fine-tuning
from a run (``pgr2m train tokenizer --root-weight W --balance ALPHA --init RUN``). Tiny models, procedural clips."""

from __future__ import annotations

import pytest
import torch
from tiny_dataset import write_clips

from pgr2m.cli import main
from pgr2m.data.dataset import MotionDataset, TokenizerWindows
from pgr2m.data.procedural import walk, wave
from pgr2m.errors import InputError
from pgr2m.model.checkpoint import load_checkpoint
from pgr2m.model.tokenizer import Tokenizer, TokenizerConfig, tokenizer_config
from pgr2m.training.loop import DistributedContext, _ResumableSampler
from pgr2m.training.tokenizer import pose_code_parser, train_tokenizer, window_balance_weights

WALK = "a person walks forward"          # Bandai Namco captions: action labels walk / wave-right-hand
WAVE = "a person waves the right hand"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("tok") / "data"
    clips = {f"wave{i}": (wave(seconds=3.3 + 0.1 * i, side="right"), WAVE) for i in range(5)}
    clips["walk"] = (walk(seconds=3.5), WALK)
    return write_clips(root, clips, list(clips), val=["wave0", "walk"])


def test_root_weight_adds_the_root_slice_loss():
    torch.manual_seed(0)
    pred, target = torch.randn(2, 8, 263), torch.randn(2, 8, 263)
    plain = Tokenizer(tokenizer_config("tiny"))
    weighted = Tokenizer(TokenizerConfig(**{**plain.config.__dict__, "root_weight": 2.0}))
    root = torch.nn.functional.smooth_l1_loss(pred[..., :4], target[..., :4])
    torch.testing.assert_close(weighted.reconstruction_loss(pred, target),
                               plain.reconstruction_loss(pred, target) + 2.0 * root)
    # only the root features move the extra term: a wrong travel costs more, a wrong arm the same
    arm = target.clone()
    arm[..., 100] += 3.0
    travel = target.clone()
    travel[..., 2] += 3.0
    assert torch.isclose(weighted.reconstruction_loss(arm, target), plain.reconstruction_loss(arm, target))
    assert weighted.reconstruction_loss(travel, target) > plain.reconstruction_loss(travel, target) + 1.0
    with pytest.raises(InputError, match="loss weights must be ≥ 0"):
        TokenizerConfig(root_weight=-1.0)


def test_balanced_windows_draw_the_rare_action_at_the_asked_rate(data):
    """5 wave clips, 1 walk: uniform 1/6; α = 1: half; α = 0.5: 1/(1 + 5·5^-0.5) ≈ 30.9 %."""
    windows = TokenizerWindows(MotionDataset(data, "train"), pose_codes=pose_code_parser(), seed=0)
    walk_index = windows.names.index("walk")
    ctx = DistributedContext(0, 1, 0, torch.device("cpu"))
    for alpha, rate in ((0.0, 1 / 6), (0.5, 1 / (1 + 5 * 5 ** -0.5)), (1.0, 0.5)):
        w = window_balance_weights(windows, alpha)
        assert w.sum() == pytest.approx(len(w))
        sampler = _ResumableSampler(windows, ctx, seed=3, weights=w)
        drawn = []
        for epoch in range(600):
            sampler.set_epoch(epoch)
            drawn += list(sampler)
        assert drawn.count(walk_index) / len(drawn) == pytest.approx(rate, abs=0.03), alpha
    with pytest.raises(InputError, match="balance alpha must be in"):
        window_balance_weights(windows, 1.5)


def _cli(data, out, *extra):
    return main(["train", "tokenizer", "--data", str(data), "--out", str(out), "--config", "tiny", "--steps", "2",
                 "--batch-size", "4", "--eval-every", "2", "--quiet", *extra])


def test_init_starts_from_the_given_weights(data, tmp_path):
    torch.set_num_threads(1)
    assert _cli(data, tmp_path / "a") == 0
    a = load_checkpoint(tmp_path / "a" / "last").state_dict
    # learning rate 0: the fine-tuned run's weights are the init's exactly (codebooks are not refilled)
    train_tokenizer(data, tmp_path / "b", config="tiny", steps=2, batch_size=4, lr=0.0, progress=False,
                    init=tmp_path / "a", root_weight=1.0, balance=0.5)
    ck = load_checkpoint(tmp_path / "b" / "last")
    for k, v in a.items():
        torch.testing.assert_close(ck.state_dict[k], v, rtol=0, atol=0, msg=k)
    assert ck.config["root_weight"] == 1.0 and ck.extra["balance"] == 0.5
    assert ck.extra["init"] == str(tmp_path / "a")
    # the CLI: with the preset's learning rate the run moves on from the init
    assert _cli(data, tmp_path / "c", "--init", str(tmp_path / "a"), "--root-weight", "1", "--balance", "1") == 0
    moved = load_checkpoint(tmp_path / "c" / "last")
    assert moved.config["root_weight"] == 1.0
    deltas = [float((moved.state_dict[k] - a[k]).abs().max()) for k in a if a[k].is_floating_point()]
    assert 0 < max(deltas) < 0.1
    # another architecture is refused with the fields that differ; so is a bad alpha
    assert _cli(data, tmp_path / "d", "--init", str(tmp_path / "a"), "--backend", "como") == 2
    assert _cli(data, tmp_path / "e", "--balance", "2") == 2


def test_decoder_only_fine_tuning_with_edge_tokens_keeps_every_other_weight(data, tmp_path):
    torch.set_num_threads(1)
    assert _cli(data, tmp_path / "a") == 0
    a = load_checkpoint(tmp_path / "a" / "last").state_dict
    assert _cli(data, tmp_path / "b", "--init", str(tmp_path / "a"), "--edge-tokens", "2", "--decoder-only",
                "--lr", "1e-3") == 0
    ck = load_checkpoint(tmp_path / "b" / "last")
    assert ck.config["edge_tokens"] == 2 and ck.extra["decoder_only"] is True
    assert Tokenizer.from_loaded(ck).config.edge_tokens == 2                   # decoded so where it is used
    for k, v in a.items():
        same = torch.equal(ck.state_dict[k], v)
        assert same != k.startswith("decoder.") or not v.is_floating_point(), k   # the decoder alone moved
    assert _cli(data, tmp_path / "c", "--decoder-only") == 2                  # a decoder of what? (no --init)
