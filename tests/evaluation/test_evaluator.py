"""The text–motion matching evaluator: shapes, padding, storage, training, official weights, GloVe inputs."""

from __future__ import annotations

import json
import pickle
from collections import OrderedDict

import numpy as np
import pytest
import torch
from torch import nn

from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.procedural import squat, walk, wave
from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import (
    CHECKPOINT_KIND,
    EVALUATOR_CONFIGS,
    Evaluator,
    TextMotionEvaluator,
    TokenFeatureText,
    matching_loss,
    with_text_dims,
)
from pgr2m.evaluation.matching_samples import MatchingSamples
from pgr2m.interop.official_evaluator import (
    POS_TAGS,
    GloveText,
    load_official_evaluator,
    map_official_state_dict,
)
from pgr2m.model.checkpoint import save_checkpoint
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.training.evaluator import train_evaluator

TINY = with_text_dims(EVALUATOR_CONFIGS["tiny"], 16, 0)

CLIPS = {
    "walk_a": (lambda: walk(seconds=2.6), "a person walks forward"),
    "walk_b": (lambda: walk(seconds=3.4, speed_mps=1.8), "someone walks ahead quickly"),
    "wave_a": (lambda: wave(seconds=2.4, side="right"), "a person waves the right hand"),
    "wave_b": (lambda: wave(seconds=3.0, side="left"), "a person waves the left hand"),
    "squat_a": (lambda: squat(seconds=2.2), "a person squats down"),
    "squat_b": (lambda: squat(seconds=3.2), "someone does a deep squat"),
    "walk_s": (lambda: walk(seconds=2.2, speed_mps=0.8), "a person walks slowly"),
    "wave_s": (lambda: wave(seconds=2.2, side="left"), "someone waves with the left arm"),
}


def write_dataset(root, names=None):
    """A HumanML3D-layout folder of procedural clips (43–67 frames); tokens tagged OTHER."""
    names = list(names or CLIPS)
    for sub in ("new_joint_vecs", "new_joints", "texts", "meta"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    feats = []
    for name in names:
        make, text = CLIPS[name]
        f = joints_to_features(make().positions).astype(np.float32)
        feats.append(f)
        np.save(root / "new_joint_vecs" / f"{name}.npy", f)
        np.save(root / "new_joints" / f"{name}.npy", features_to_joints(f))
        tokens = " ".join(f"{w}/OTHER" for w in text.split())
        (root / "texts" / f"{name}.txt").write_text(f"{text}#{tokens}#0.0#0.0\n")
    data = np.concatenate(feats)
    np.save(root / "meta" / "mean.npy", data.mean(0).astype(np.float32))
    np.save(root / "meta" / "std.npy", (data.std(0) + 0.05).astype(np.float32))
    (root / "train.txt").write_text("\n".join(names) + "\n")
    (root / "val.txt").write_text("\n".join(names[:4]) + "\n")
    (root / "test.txt").write_text("\n".join(names) + "\n")
    return root


def _evaluator(seed=0, cfg=TINY):
    torch.manual_seed(seed)
    model = TextMotionEvaluator(cfg)
    return Evaluator(model, TokenFeatureText(HashedBagOfWords(16)), np.zeros(263), np.ones(263))


def test_embedding_shapes_and_bad_inputs():
    ev = _evaluator()
    feats = [np.random.default_rng(i).normal(size=(40 + 4 * i, 263)).astype(np.float32) for i in range(3)]
    assert ev.embed_motions(feats).shape == (3, 16)
    assert ev.embed_texts(["a person walks", "someone jumps up high"]).shape == (2, 16)
    with pytest.raises(InputError, match="expected"):
        ev.embed_motions([np.zeros((40, 250), np.float32)])
    with pytest.raises(InputError, match="lengths must lie"):
        ev.model.embed_motion(torch.zeros(1, 40, 263), torch.tensor([41]))


def test_padding_never_changes_an_embedding():
    ev = _evaluator()
    rng = np.random.default_rng(0)
    short = rng.normal(size=(42, 263)).astype(np.float32)  # not a multiple of 4 either
    long = rng.normal(size=(120, 263)).astype(np.float32)
    alone = ev.embed_motions([short])
    together = ev.embed_motions([long, short])
    assert np.allclose(alone[0], together[1], atol=1e-5)
    # whatever sits in the padding is ignored
    batch = torch.from_numpy(rng.normal(size=(1, 80, 263)).astype(np.float32) * 100)
    batch[0, :42] = torch.from_numpy(short)
    with torch.no_grad():
        garbage = ev.model.embed_motion(batch, torch.tensor([42])).numpy()
    assert np.allclose(alone, garbage, atol=1e-5)
    # texts: padded to a longer batch mate, same embedding
    t1 = ev.embed_texts(["walk"])
    t2 = ev.embed_texts(["walk", "a person walks forward and then turns around to the left"])
    assert np.allclose(t1[0], t2[0], atol=1e-5)


def test_reference_padding_mode_leaks_padding_as_the_reference():
    # mask_padding=False is the official behaviour: frames past the length reach the last movement step
    from dataclasses import replace

    ev = _evaluator(cfg=replace(TINY, mask_padding=False))
    rng = np.random.default_rng(1)
    x = torch.from_numpy(rng.normal(size=(1, 80, 263)).astype(np.float32))
    with torch.no_grad():
        a = ev.model.embed_motion(x, torch.tensor([40]))
        x[0, 40:] = 5.0
        b = ev.model.embed_motion(x, torch.tensor([40]))
    assert not torch.allclose(a, b)


def test_matching_loss_by_hand():
    text = torch.tensor([[0.0, 0.0], [3.0, 4.0]])
    motion = torch.tensor([[1.0, 0.0], [3.0, 4.0]])
    out = matching_loss(text, motion, margin=10.0, shift=1)
    # positives: d² = 1 and 0 → 0.5; negatives: d(t0, m1) = 5, d(t1, m0) = √20 → mean of (10−d)²
    neg = ((10 - 5) ** 2 + (10 - np.sqrt(20)) ** 2) / 2
    assert float(out.positive) == pytest.approx(0.5) and float(out.negative) == pytest.approx(neg, rel=1e-6)
    assert float(out.loss) == pytest.approx(0.5 + neg, rel=1e-6)
    # the same caption twice is not a negative pair
    same = matching_loss(text, motion, 10.0, 1, text_ids=torch.tensor([7, 7]))
    assert float(same.negative) == 0.0
    with pytest.raises(InputError, match="shift"):
        matching_loss(text, motion, 10.0, 0)


def test_save_load_gives_the_same_embeddings(tmp_path):
    ev = _evaluator(seed=3)
    folder = save_checkpoint(tmp_path / "ev" / "best", ev.model, ev.config, kind=CHECKPOINT_KIND, extra=ev.extra())
    again = Evaluator.load(tmp_path / "ev")
    assert again.source == str(folder)
    feats = [np.random.default_rng(5).normal(size=(64, 263)).astype(np.float32)]
    assert np.array_equal(ev.embed_motions(feats), again.embed_motions(feats))
    assert np.array_equal(ev.embed_texts(["a man kicks"]), again.embed_texts(["a man kicks"]))
    with pytest.raises(InputError, match="not an evaluator run"):
        Evaluator.load(tmp_path / "nothing")


def test_matching_samples_follow_the_eval_crop_rule(tmp_path):
    from pgr2m.data.dataset import MotionDataset

    data = write_dataset(tmp_path / "d")
    samples = MatchingSamples(MotionDataset(data, "test"), seed=0)
    lengths = {}
    for r in range(40):
        samples.reseed(r)
        for i in range(len(samples)):
            it = samples[i]
            full = samples.entries[i].stop - samples.entries[i].start
            assert it.length % 4 == 0 and it.features.shape == (it.length, 263)
            lengths.setdefault(i, set()).add(full // 4 * 4 - it.length)
    # both crops occur: ⌊L/4⌋·4 and one unit less
    assert all(v == {0, 4} for v in lengths.values())


def test_a_run_without_a_validation_split_says_it_has_no_best(tmp_path, capsys):
    """With no val split nothing selects OUT/best, and the command named it anyway ("checkpoints: OUT/best (best
    val R-precision top-1), OUT/last": a folder that was not there). It names last/ and says why."""
    from pgr2m.cli import main

    data = write_dataset(tmp_path / "d")
    (data / "val.txt").unlink()
    assert main(["train", "evaluator", "--data", str(data), "--config", "tiny", "--steps", "4",
                 "--out", str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert not (tmp_path / "run" / "best").exists() and (tmp_path / "run" / "last").is_dir()
    assert "no best/: the data has no validation split" in out and str(tmp_path / "run" / "best") not in out
    assert Evaluator.load(tmp_path / "run").config.word_dim == 16          # the run still resolves (to last/)


def test_tiny_training_run_lowers_the_matching_loss(tmp_path):
    data = write_dataset(tmp_path / "d")
    result = train_evaluator(data, tmp_path / "run", config="tiny", steps=40, progress=False)
    losses = [r["loss"] for r in result.history if r.get("split") == "train"]
    assert len(losses) >= 4 and np.mean(losses[-2:]) < 0.8 * np.mean(losses[:2])
    assert (tmp_path / "run" / "best" / "config.json").is_file()
    cfg = json.loads((tmp_path / "run" / "last" / "config.json").read_text())
    assert cfg["kind"] == CHECKPOINT_KIND and cfg["extra"]["text"]["kind"] == "token_features"
    ev = Evaluator.load(tmp_path / "run")
    assert ev.config.word_dim == 16 and ev.embed_texts(["a person squats down"]).shape == (1, 16)


# ----------------------------------------------------------------------------------------- official layout

def _official_blob(cfg):
    """State dicts laid out as Guo et al.'s modules (built here from torch layers, not from pgr2m)."""
    torch.manual_seed(11)
    movement = nn.Sequential(nn.Conv1d(259, cfg.movement_hidden, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
                             nn.Conv1d(cfg.movement_hidden, cfg.movement_latent, 4, 2, 1), nn.Dropout(0.2),
                             nn.LeakyReLU(0.2))
    out_net = nn.Linear(cfg.movement_latent, cfg.movement_latent)
    mov = {f"main.{k}": v for k, v in movement.state_dict().items()}
    mov.update({f"out_net.{k}": v for k, v in out_net.state_dict().items()})

    def gru_head(d_in, hidden, d_out, pos=None):
        sd = {}
        if pos:
            sd.update({f"pos_emb.{k}": v for k, v in nn.Linear(pos, d_in).state_dict().items()})
        sd.update({f"input_emb.{k}": v for k, v in nn.Linear(d_in, hidden).state_dict().items()})
        sd.update({f"gru.{k}": v for k, v in nn.GRU(hidden, hidden, batch_first=True,
                                                    bidirectional=True).state_dict().items()})
        head = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.2),
                             nn.Linear(hidden, d_out))
        sd.update({f"output_net.{k}": v for k, v in head.state_dict().items()})
        sd["hidden"] = torch.randn(2, 1, hidden)
        return sd, movement, out_net

    motion, _, _ = gru_head(cfg.movement_latent, cfg.motion_hidden, cfg.embed_dim)
    text, _, _ = gru_head(300, cfg.text_hidden, cfg.embed_dim, pos=15)
    blob = {"movement_encoder": mov, "motion_encoder": motion, "text_encoder": text, "epoch": 7, "iter": 1234}
    return blob, movement, out_net


def _glove(folder, words=("unk", "sos", "eos", "a", "person", "walk", "left")):
    folder.mkdir()
    vecs = np.random.default_rng(2).normal(size=(len(words), 300)).astype(np.float32)
    np.save(folder / "our_vab_data.npy", vecs)
    with open(folder / "our_vab_idx.pkl", "wb") as fh:
        pickle.dump({w: i for i, w in enumerate(words)}, fh)
    with open(folder / "our_vab_words.pkl", "wb") as fh:
        pickle.dump(list(words), fh)
    return folder, vecs


def test_official_weights_load_through_the_key_map(tmp_path):
    cfg = EVALUATOR_CONFIGS["tiny"]
    blob, movement, out_net = _official_blob(cfg)
    (tmp_path / "t2m" / "text_mot_match" / "model").mkdir(parents=True)
    torch.save(blob, tmp_path / "t2m" / "text_mot_match" / "model" / "finest.tar")
    glove, vecs = _glove(tmp_path / "glove")
    meta = tmp_path / "meta"
    meta.mkdir()
    np.save(meta / "mean.npy", np.zeros(263, np.float32))
    np.save(meta / "std.npy", np.ones(263, np.float32))
    from pgr2m.interop.loading import load_evaluator

    ev = load_evaluator(tmp_path / "t2m", glove=glove, meta=meta)
    c = ev.config
    assert (c.movement_hidden, c.motion_hidden, c.text_hidden, c.embed_dim, c.word_dim, c.pos_dim) == (
        cfg.movement_hidden, cfg.motion_hidden, cfg.text_hidden, cfg.embed_dim, 300, 15)
    assert not c.mask_padding and ev.pad_to == 196
    state = ev.model.state_dict()
    assert torch.equal(state["movement.conv2.weight"], blob["movement_encoder"]["main.3.weight"])
    assert torch.equal(state["text.gru.weight_hh_l0_reverse"], blob["text_encoder"]["gru.weight_hh_l0_reverse"])
    assert torch.equal(state["motion.hidden"], blob["motion_encoder"]["hidden"])
    # the movement encoder computes what the reference layout computes (eval mode, full-length input)
    x = torch.randn(2, 48, 263)
    movement.eval()
    with torch.no_grad():
        ref = out_net(movement(x[..., :259].transpose(1, 2)).transpose(1, 2))
        ours = ev.model.movement(x[..., :259], torch.tensor([48, 48]))
    assert torch.allclose(ref, ours, atol=1e-6)
    # text side: GloVe + POS one-hots under the reference's token rules
    emb = ev.embed_texts(["a person walks"], [["a/DET", "person/NOUN", "walk/VERB"]])
    assert emb.shape == (1, cfg.embed_dim) and np.isfinite(emb).all()
    assert ev.embed_motions([np.zeros((60, 263), np.float32)]).shape == (1, cfg.embed_dim)
    assert set(map_official_state_dict(blob)) == set(state)


def test_official_loader_refuses_unknown_keys_and_code_pickles(tmp_path):
    blob, _, _ = _official_blob(EVALUATOR_CONFIGS["tiny"])
    blob["motion_encoder"] = dict(blob["motion_encoder"])
    bad = {**blob, "movement_encoder": {**blob["movement_encoder"], "extra.weight": torch.zeros(1)}}
    with pytest.raises(InputError, match="unexpected parameter"):
        map_official_state_dict(bad)
    with pytest.raises(InputError, match="lacks 'text_encoder'"):
        map_official_state_dict({k: v for k, v in blob.items() if k != "text_encoder"})
    folder = tmp_path / "g"
    folder.mkdir()
    np.save(folder / "our_vab_data.npy", np.zeros((1, 300), np.float32))
    with open(folder / "our_vab_idx.pkl", "wb") as fh:
        pickle.dump(OrderedDict(unk=0), fh)  # needs a class: refused
    with pytest.raises(InputError, match="refusing"):
        GloveText(folder)
    with pytest.raises(InputError, match="finest.tar"):
        load_official_evaluator(tmp_path / "none", folder, folder)


def test_glove_token_rules(tmp_path):
    glove, vecs = _glove(tmp_path / "glove")
    text = GloveText(glove)
    w = text(["x"], [["a/DET", "person/NOUN", "walk/VERB", "left/ADJ", "zebra/NOUN"]])
    assert w.words.shape == (1, 22, 300) and w.pos.shape == (1, 22, 15) and int(w.lengths[0]) == 7
    tags = [POS_TAGS[int(i)] for i in w.pos[0].argmax(-1)]
    # sos, a, person, walk (an action VIP word), left (a location VIP word), unknown word, eos, then unk padding
    assert tags[:7] == ["OTHER", "DET", "NOUN", "Act_VIP", "Loc_VIP", "OTHER", "OTHER"]
    assert torch.equal(w.words[0, 1], torch.from_numpy(vecs[3]))  # "a"
    assert torch.equal(w.words[0, 5], torch.from_numpy(vecs[0]))  # unknown → unk
    assert torch.equal(w.words[0, 21], torch.from_numpy(vecs[0]))  # padding → unk
    long = text(["x"], [["a/DET"] * 30])
    assert int(long.lengths[0]) == 22
    with pytest.raises(InputError, match="word/POS"):
        text(["x"])


def test_training_on_glove_inputs_reads_the_caption_tokens(tmp_path):
    data = write_dataset(tmp_path / "d", names=["walk_s", "wave_a", "squat_a", "wave_s"])
    glove, _ = _glove(tmp_path / "glove", words=("unk", "sos", "eos", "a", "person", "walks", "waves"))
    result = train_evaluator(data, tmp_path / "run", config="tiny", text_encoder=f"glove:{glove}", steps=4,
                             progress=False)
    assert result.step == 4
    ev = Evaluator.load(tmp_path / "run")
    assert isinstance(ev.text, GloveText) and (ev.config.word_dim, ev.config.pos_dim) == (300, 15)
    emb = ev.embed_texts(["a person walks"], [["a/DET", "person/NOUN", "walks/VERB"]])
    assert emb.shape == (1, 16) and np.isfinite(emb).all()


def test_resumed_training_matches_an_uninterrupted_run(tmp_path):
    data = write_dataset(tmp_path / "d", names=["walk_s", "wave_a", "squat_a", "wave_s", "walk_a"])
    train_evaluator(data, tmp_path / "full", config="tiny", steps=12, progress=False)
    train_evaluator(data, tmp_path / "part", config="tiny", steps=6, progress=False)
    train_evaluator(data, tmp_path / "part", config="tiny", steps=12, resume=True, progress=False)
    full = (tmp_path / "full" / "last" / "model.safetensors").read_bytes()
    assert (tmp_path / "part" / "last" / "model.safetensors").read_bytes() == full
