"""What the Transformers train on: windows of long clips, class-balanced draws, and fine-tuning from a run
(``pgr2m train base|refine --long-clips window --balance ALPHA --init RUN``). Tiny models on procedural clips."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
import torch
from tiny_dataset import write_clips

from pgr2m.cli import main
from pgr2m.data.dataset import MotionDataset, TextMotionSamples
from pgr2m.data.procedural import walk, wave
from pgr2m.errors import InputError
from pgr2m.model.checkpoint import load_checkpoint, save_checkpoint
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.training.loop import DistributedContext, _ResumableSampler
from pgr2m.training.transformer_samples import Sampling, TransformerSamples, caption_action
from pgr2m.training.transformers import train_base, train_refine

WALK = "a person walks forward"          # Bandai Namco captions: their action labels are walk / wave-right-hand
WAVE = "a person waves the right hand"


@pytest.fixture(scope="module")
def long_data(tmp_path_factory):
    """Two short clips (43, 45 frames) and one long walk (7 s = 141 frames), too long for the tiny models' 49."""
    root = tmp_path_factory.mktemp("long") / "data"
    clips = {"short": (walk(seconds=2.1), WALK), "short2": (wave(seconds=2.2, side="right"), WAVE),
             "long": (walk(seconds=7.0), WALK)}
    return write_clips(root, clips, ["short", "short2", "long"])


@pytest.fixture(scope="module")
def tok(tmp_path_factory):
    torch.manual_seed(0)
    cfg = tokenizer_config("tiny")
    return save_checkpoint(tmp_path_factory.mktemp("tok") / "best", Tokenizer(cfg), cfg, kind="tokenizer").parent


def test_long_clips_are_dropped_or_windowed(long_data):
    ds = MotionDataset(long_data, "train")
    n_long = ds.features("long").shape[0]
    dropped = TextMotionSamples(ds, min_len=40, max_len=49, unit=4)
    assert [e.name for e in dropped.entries] == ["short", "short2"]
    windows = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=3, long_clips="window")
    assert [(e.name, e.window) for e in windows.entries] == [("short", False), ("short2", False), ("long", True)]
    starts, lengths = set(), set()
    for _ in range(60):
        item = windows[2]
        assert item.length % 4 == 0 and 40 <= item.length < 49 and item.start % 4 == 0
        assert item.start + item.length <= n_long and item.text == WALK
        np.testing.assert_array_equal(item.motion.numpy(), ds.normalised("long")[item.start: item.start + item.length])
        starts.add(item.start)
        lengths.add(item.length)
    assert lengths == {40, 44, 48} and len(starts) > 10 and max(starts) > n_long - 60   # the whole clip is used
    with pytest.raises(InputError, match="long_clips must be one of drop, window"):
        TextMotionSamples(ds, long_clips="crop")


def test_windows_reach_the_batches_and_train(long_data, tok, tmp_path):
    """A split of long clips only: nothing to train on with the reference's rule, windows of 40–48 frames with
    the window rule, both Transformers (the refine's residual targets are the tokenizer's codes of the window)."""
    clips = {"long": (walk(seconds=7.0), WALK), "long2": (walk(seconds=6.0), WALK), "short": (walk(seconds=2.1), WALK)}
    only_long = write_clips(tmp_path / "data", clips, ["long", "long2"], val=["short"])  # val: the reference's rule
    with pytest.raises(InputError, match="no clip between 40 and 49 frames"):
        train_base(only_long, tok, tmp_path / "b0", config="tiny", steps=2, progress=False)
    ds = MotionDataset(only_long, "train")
    tokenizer = load_checkpoint(tok / "best")
    model = Tokenizer(tokenizer_config("tiny"))
    model.load_state_dict(tokenizer.state_dict)
    model.eval()
    from pgr2m.training.transformers import make_text_encoder

    samples = TransformerSamples(ds, make_text_encoder("hashed:16", "tiny"), 4, False, 12, model, "body", 0,
                                 long_clips="window")
    seen = Counter()
    for _ in range(20):
        item = samples[0]
        n = int(item["length"])
        assert 9 <= n <= 12 and item["pose"].shape == (n, 392) and item["residual"].shape[1] == n
        seen[n] += 1
    assert len(seen) >= 2
    base = train_base(only_long, tok, tmp_path / "b1", config="tiny", steps=3, progress=False,
                      sampling=Sampling(long_clips="window"))
    refine = train_refine(only_long, tok, tmp_path / "b1", tmp_path / "r1", config="tiny", steps=3,
                          progress=False, sampling=Sampling(long_clips="window"))
    assert base.step == refine.step == 3
    assert load_checkpoint(tmp_path / "r1" / "last").extra["sampling"] == {"long_clips": "window", "balance": 0.0}
    # the vocabulary of a model trained on windows counts the long clips (there is no other clip to count)
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "model.json").write_text(json.dumps({"refine": str(tmp_path / "r1")}))
    assert main(["vocab", "build", "--data", str(only_long), "--model", str(bundle)]) == 0
    assert json.loads((bundle / "vocab" / "vocab.json").read_text())["source"]["clips"] == 2


def _ctx():
    return DistributedContext(0, 1, 0, torch.device("cpu"))


def test_balanced_sampler_draws_the_rare_class_at_the_asked_rate(tmp_path):
    """9 wave clips and 1 walk clip: uniform draws give the walk 10 %, α = 1 gives each action half, α = 0.5
    gives 1/(1 + 9·3^-1) = 25 %."""
    clips = {f"wave{i}": (wave(seconds=2.1 + 0.05 * i, side="right"), WAVE) for i in range(9)}
    clips["walk"] = (walk(seconds=2.2), WALK)
    root = write_clips(tmp_path / "data", clips, list(clips))
    samples = TextMotionSamples(MotionDataset(root, "train"), min_len=40, max_len=200)
    walk_index = [e.name for e in samples.entries].index("walk")
    assert caption_action(WALK) == "walk" and caption_action(WAVE) == "wave-right-hand"
    assert caption_action("a person juggles") is None
    for alpha, rate in ((0.0, 0.1), (0.5, 0.25), (1.0, 0.5)):
        w = samples.balance_weights(alpha, caption_action)
        assert w.sum() == pytest.approx(len(w))
        sampler = _ResumableSampler(samples, _ctx(), seed=7, weights=w)
        drawn = []
        for epoch in range(400):
            sampler.set_epoch(epoch)
            drawn += list(sampler)
        share = drawn.count(walk_index) / len(drawn)
        assert share == pytest.approx(rate, abs=0.03), alpha
    # an epoch's draws are a function of (seed, epoch): a resumed run skips into the same order
    sampler.set_epoch(5)
    first = list(sampler)
    sampler.skip = 4
    assert list(sampler) == first[4:]
    sampler.skip = 0
    sampler.set_epoch(6)
    assert list(sampler) != first
    with pytest.raises(InputError, match="balance alpha must be in"):
        samples.balance_weights(1.5, caption_action)
    with pytest.raises(InputError, match="sample weights must be 10"):
        _ResumableSampler(samples, _ctx(), seed=7, weights=np.ones(3))


def test_init_starts_from_the_given_weights(long_data, tok, tmp_path):
    first = train_base(long_data, tok, tmp_path / "a", config="tiny", steps=4, progress=False)
    assert first.step == 4
    a = load_checkpoint(tmp_path / "a" / "last").state_dict
    # learning rate 0: the fine-tuned run's weights are exactly the init's; without init they are fresh ones
    train_base(long_data, tok, tmp_path / "b", config="tiny", steps=2, lr=0.0, progress=False, init=tmp_path / "a",
               sampling=Sampling(long_clips="window", balance=0.5))
    ck = load_checkpoint(tmp_path / "b" / "last")
    for k, v in a.items():
        torch.testing.assert_close(ck.state_dict[k], v, rtol=0, atol=0, msg=k)
    assert ck.extra["init_relative"] == "../a/best" and ck.extra["train_config"]["steps"] == 2
    assert ck.extra["sampling"] == {"long_clips": "window", "balance": 0.5}
    train_base(long_data, tok, tmp_path / "c", config="tiny", steps=2, lr=0.0, progress=False)
    fresh = load_checkpoint(tmp_path / "c" / "last").state_dict
    assert any(not torch.equal(fresh[k], a[k]) for k in a)
    # the CLI: with a learning rate the run moves on from the init, on a fresh schedule of its own
    assert main(["train", "base", "--data", str(long_data), "--tokenizer", str(tok), "--config", "tiny",
                 "--init", str(tmp_path / "a"), "--steps", "2", "--long-clips", "window", "--balance", "0.5",
                 "--out", str(tmp_path / "d"), "--quiet"]) == 0
    moved = load_checkpoint(tmp_path / "d" / "last")
    assert moved.extra["step"] == 2 and moved.extra["init"] == str(tmp_path / "a")
    assert moved.extra["sampling"] == {"long_clips": "window", "balance": 0.5}
    assert any(not torch.equal(moved.state_dict[k], a[k]) for k in a)
    deltas = [float((moved.state_dict[k] - a[k]).abs().max()) for k in a if a[k].is_floating_point()]
    assert max(deltas) < 0.1      # two steps from the init's weights, not from a fresh initialisation
    assert main(["train", "base", "--data", str(long_data), "--tokenizer", str(tok), "--config", "tiny",
                 "--balance", "2", "--out", str(tmp_path / "x"), "--quiet"]) == 2

    # the refine keeps the init's frozen pose-code embedding, not the --base run's
    train_refine(long_data, tok, tmp_path / "a", tmp_path / "ra", config="tiny", steps=2, progress=False)
    ra = load_checkpoint(tmp_path / "ra" / "last").state_dict
    train_refine(long_data, tok, tmp_path / "d", tmp_path / "rb", config="tiny", steps=2, lr=0.0, progress=False,
                 init=tmp_path / "ra")
    rb = load_checkpoint(tmp_path / "rb" / "last")
    for k, v in ra.items():
        torch.testing.assert_close(rb.state_dict[k], v, rtol=0, atol=0, msg=k)
    assert "pose_embedding_from" in rb.extra

    with pytest.raises(InputError, match="expected a 'base_transformer' one"):
        train_base(long_data, tok, tmp_path / "e", config="tiny", steps=1, progress=False, init=tmp_path / "ra")
    with pytest.raises(InputError, match="another config"):
        train_base(long_data, tok, tmp_path / "f", config="tiny", steps=1, progress=False, init=tmp_path / "a",
                   text_encoder="hashed:8")
    assert json.loads((tmp_path / "b" / "last" / "config.json").read_text())["extra"]["init_step"] == 4


def test_captions_can_be_drawn_without_forward(long_data, tok, tmp_path):
    from pgr2m.data.captions import bandai_namco_captions, without_forward

    caps = bandai_namco_captions("walk", "elderly")
    plain = [without_forward(c) for c in caps]
    assert [c.text for c in plain] == ["a person walks like an elderly person",
                                       "someone is walking slowly like an old person",
                                       "a man takes a walk with an aged posture",
                                       "like an elderly person, the person walks"]
    assert all("forward/ADV" not in c.tokens and "ahead/ADV" not in c.tokens for c in plain)
    assert plain[0].tokens == tuple(t for t in caps[0].tokens if t != "forward/ADV")
    assert without_forward(bandai_namco_captions("walk-back", "normal")[0]) is None    # "backward" stays
    ds = MotionDataset(long_data, "train")
    same = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5)
    zero = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_forward=0.0)
    assert [same[0].text for _ in range(8)] == [zero[0].text for _ in range(8)]        # 0: the draws as before
    always = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_forward=1.0)
    assert {always[0].text for _ in range(8)} == {"a person walks"}
    half = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_forward=0.5)
    assert {half[0].text for _ in range(40)} == {"a person walks", WALK}
    with pytest.raises(InputError, match="drop_forward must be in"):
        TextMotionSamples(ds, drop_forward=1.5)
    with pytest.raises(InputError, match="drop_forward must be in"):
        Sampling(drop_forward=-0.1)
    # a run records it when used; the CLI passes it
    assert main(["train", "base", "--data", str(long_data), "--tokenizer", str(tok), "--config", "tiny",
                 "--steps", "2", "--drop-forward", "0.3", "--out", str(tmp_path / "f"), "--quiet"]) == 0
    assert load_checkpoint(tmp_path / "f" / "last").extra["sampling"] == {"long_clips": "drop", "balance": 0.0,
                                                                          "drop_forward": 0.3}


def test_styled_captions_can_be_drawn_as_their_action_s_plain_wording(tmp_path):
    """``drop_style``: a styled caption is sometimes trained as one of its action's plain wordings (mirrored
    captions as their mirrored action's), so a plain prompt stands for every style of the action."""
    from pgr2m.data.captions import bandai_namco_captions, mirror_caption, without_style

    left_happy = bandai_namco_captions("walk-left", "happy")[0].text
    plain_left = {"a person walks to the left", "someone walks toward the left"}     # no "normally", "calmly"
    assert {c.text for c in bandai_namco_captions("walk-left", "normal")} > plain_left
    assert {c.text for c in without_style(left_happy)} == plain_left
    mirrored = mirror_caption(bandai_namco_captions("walk-left", "happy")[1]).text          # "… toward the right …"
    assert {c.text for c in without_style(mirrored)} == {"a person walks to the right",
                                                         "someone walks toward the right"}
    assert without_style("a person walks to the left") is None and without_style("a person juggles") is None
    root = write_clips(tmp_path / "d", {"a": (walk(seconds=2.1), left_happy), "b": (walk(seconds=2.2), WALK)},
                       ["a", "b"])
    ds = MotionDataset(root, "train")
    same = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5)
    zero = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_style=0.0)
    assert [same[i % 2].text for i in range(8)] == [zero[i % 2].text for i in range(8)]    # 0: as before
    always = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_style=1.0)
    i = [e.name for e in always.entries].index("a")
    drawn = {always[i].text for _ in range(60)}
    assert drawn == plain_left                                                          # every plain wording
    assert {always[1 - i].text for _ in range(8)} == {WALK}                            # plain already: unchanged
    half = TextMotionSamples(ds, min_len=40, max_len=49, unit=4, seed=5, drop_style=0.5)
    assert left_happy in {half[i].text for _ in range(40)}
    with pytest.raises(InputError, match="drop_style must be in"):
        TextMotionSamples(ds, drop_style=2.0)
    with pytest.raises(InputError, match="drop_style must be in"):
        Sampling(drop_style=-1.0)
