"""Text encoders: shapes, masks, determinism, offline loading, the CLIP path on a tiny random model."""

from __future__ import annotations

import json

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.model.text_encoder import (
    CLIPTextEncoder,
    HashedBagOfWords,
    MiniLMEncoder,
    condition_prefix,
    text_encoder_from_spec,
)


def test_hashed_shapes_mask_and_determinism():
    enc = HashedBagOfWords(dim=16)
    f = enc.encode(["a person walks forward", "jump"])
    assert f.tokens.shape == (2, 4, 16) and f.mask.shape == (2, 4) and f.sentence.shape == (2, 16)
    assert f.mask.tolist() == [[True] * 4, [True, False, False, False]]
    assert torch.all(f.tokens[1, 1:] == 0)
    g = HashedBagOfWords(dim=16).encode(["jump"])
    assert torch.equal(g.sentence[0], f.sentence[1])      # same word → same vector in a fresh encoder
    assert not torch.allclose(f.sentence[0], f.sentence[1])


def test_bad_input_is_an_input_error():
    enc = HashedBagOfWords(dim=8)
    with pytest.raises(InputError, match="at least one text"):
        enc.encode([])
    with pytest.raises(InputError, match="expected a str"):
        enc.encode(["ok", 3])
    with pytest.raises(InputError, match="not UTF-8"):             # a shell's $'walk \xff': an internal error
        enc.encode(["walk \udcff"])
    with pytest.raises(InputError, match="unknown text encoder backend"):
        text_encoder_from_spec({"backend": "word2vec"})


def test_condition_prefix_layout():
    enc = HashedBagOfWords(dim=8)
    p = condition_prefix(enc, ["a man kicks", "wave"], length=5, keywords=[["left leg", "angry"], []],
                         use_tokens=True)
    assert p.vectors.shape == (2, 5, 8) and p.mask.shape == (2, 5)
    feats = enc.encode(["a man kicks", "wave"])
    assert torch.equal(p.vectors[:, 0], feats.sentence)
    assert torch.allclose(p.vectors[0, 1], enc.encode(["left leg"]).sentence[0])
    # text 0: sentence, 2 keywords, then its first 2 tokens fill the rest; text 1: sentence + 1 token
    assert p.mask.tolist() == [[True] * 5, [True, True, False, False, False]]
    assert torch.equal(p.vectors[0, 3:], feats.tokens[0, :2])
    assert torch.all(p.vectors[1, 2:] == 0)
    with pytest.raises(InputError, match="one per text"):
        condition_prefix(enc, ["a"], length=3, keywords=[[], []])


def test_minilm_loads_offline_from_the_package(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    enc = MiniLMEncoder()
    assert enc.dim == 384
    f = enc.encode(["a person waves the right hand", "walk"])
    assert f.tokens.shape[0] == 2 and f.tokens.shape[2] == 384
    assert f.mask[0].all() and not f.mask[1].all()
    assert torch.allclose(f.sentence.norm(dim=-1), torch.ones(2), atol=1e-5)
    again = enc.encode(["walk"]).sentence[0]
    assert torch.allclose(again, f.sentence[1], atol=1e-5)        # padding does not change a sentence
    sim = f.sentence @ enc.encode(["someone waving a hand", "walking"]).sentence.T
    assert sim[0, 0] > sim[0, 1] and sim[1, 1] > sim[1, 0]         # meaning survives: a real model loaded


def test_minilm_is_transformers_bert_bit_for_bit_without_importing_it():
    """The project's own BERT forward gives transformers' BertModel numbers exactly (padded batches, long texts
    cut at 77 tokens, odd characters), and building and running it does not import transformers."""
    import subprocess
    import sys

    code = ("import sys; from pgr2m.model.text_encoder import MiniLMEncoder; MiniLMEncoder().encode(['a walk']); "
            "print('transformers' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip() == "False"
    transformers = pytest.importorskip("transformers")
    from pgr2m.model.text_encoder import minilm_folder

    folder = str(minilm_folder())
    tok = transformers.AutoTokenizer.from_pretrained(folder, local_files_only=True)
    bert = transformers.AutoModel.from_pretrained(folder, local_files_only=True).eval()
    enc = MiniLMEncoder()
    for texts in (["a person waves the right hand"], ["A MAN, running!  fast... über-café 123", "x", "walk " * 100]):
        batch = tok(texts, padding=True, truncation=True, max_length=77, return_tensors="pt")
        with torch.no_grad():
            want = bert(input_ids=batch["input_ids"], attention_mask=batch["attention_mask"]).last_hidden_state
        got = enc.encode(texts)
        assert torch.equal(got.mask, batch["attention_mask"].bool())
        m = got.mask.unsqueeze(-1)
        assert torch.equal(got.tokens * m, want * m)


def _tiny_clip_folder(tmp_path):
    transformers = pytest.importorskip("transformers")
    # a byte-level BPE vocabulary of single characters, no merges: enough for CLIPTokenizer
    chars = [chr(c) for c in range(ord("a"), ord("z") + 1)] + list("0123456789.,'!?")
    vocab = {}
    for c in chars:
        vocab[c] = len(vocab)
    for c in chars:
        vocab[c + "</w>"] = len(vocab)
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    folder = tmp_path / "clip"
    folder.mkdir()
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tok = transformers.CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"))
    tok.save_pretrained(str(folder))
    cfg = transformers.CLIPTextConfig(
        vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
        num_attention_heads=2, projection_dim=16, max_position_embeddings=77,
        bos_token_id=vocab["<|startoftext|>"],
        eos_token_id=vocab["<|endoftext|>"], pad_token_id=vocab["<|endoftext|>"])
    torch.manual_seed(0)
    transformers.CLIPTextModelWithProjection(cfg).save_pretrained(str(folder))
    return folder


def test_clip_text_tower_from_a_local_folder(tmp_path):
    folder = _tiny_clip_folder(tmp_path)
    enc = CLIPTextEncoder(folder)
    assert enc.dim == 16
    f = enc.encode(["a person jumps", "run"])
    assert f.sentence.shape == (2, 16) and f.tokens.shape[::2] == (2, 16)
    assert f.mask[0].all() and not f.mask[1].all()
    again = text_encoder_from_spec(enc.spec).encode(["run"])
    assert torch.allclose(again.sentence[0], f.sentence[1], atol=1e-5)
    with pytest.raises(InputError, match="does not exist"):
        CLIPTextEncoder(tmp_path / "missing")


def test_one_parser_for_the_string_form():
    from pgr2m.model.text_encoder import text_encoder_spec
    from pgr2m.training.evaluator import make_text_front_end
    from pgr2m.training.transformers import make_text_encoder

    assert text_encoder_spec("default", "tiny") == {"backend": "hashed", "dim": 16}
    assert text_encoder_spec("default", "paper") == {"backend": "minilm"}
    assert text_encoder_spec("hashed") == {"backend": "hashed", "dim": 64}
    assert text_encoder_spec("clip:/x/y") == {"backend": "clip", "path": "/x/y"}
    for bad in ("hashed:0", "hashed:x", "hashedfoo", "clip:", "word2vec"):
        with pytest.raises(InputError, match="text encoder"):
            text_encoder_spec(bad)
    enc = make_text_encoder("hashed:12", "tiny")
    assert isinstance(enc, HashedBagOfWords) and enc.spec == text_encoder_from_spec(enc.spec).spec
    assert enc.spec["dim"] == 12 and enc.spec["max_tokens"] == 32
    front = make_text_front_end("default", "tiny")
    assert torch.equal(front.encoder.encode(["walk"]).sentence, HashedBagOfWords(16).encode(["walk"]).sentence)
    with pytest.raises(InputError, match="glove:PATH"):
        make_text_front_end("word2vec", "tiny")
