"""generate(): lengths, END, seeds, backends, metadata, errors — on a tiny random in-memory pipeline."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tiny_models import tiny_pipeline

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import BASE_CONFIGS, BaseTransformer
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.pipeline.generate import TextToMotionModel, generate, generate_codes


@pytest.fixture(scope="module")
def pipeline():
    return tiny_pipeline()


def test_requested_length_is_honoured_and_metadata_is_complete(pipeline):
    out = generate(["a person waves", "a person walks"], pipeline, seconds=1.6, n=2, seed=3)
    assert len(out) == 4
    for m, (text, seed) in zip(out, [("a person waves", 3), ("a person waves", 4), ("a person walks", 3),
                                     ("a person walks", 4)], strict=True):
        assert m.positions.shape == (32, 22, 3)                   # 1.6 s = 8 pose-code frames = 32 frames
        assert m.fps == 20.0
        assert m.metadata["text"] == text and m.metadata["seed"] == seed
        assert m.metadata["backend"] == "pgr2m" and len(m.metadata["model_hash"]) == 64
        assert m.metadata["tokens"] == 8


def test_same_seed_same_motion_and_each_motion_reproducible_alone(pipeline):
    a = generate(["jump", "kick"], pipeline, seed=5, n=3)
    b = generate(["jump", "kick"], pipeline, seed=5, n=3)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.positions, y.positions)
    alone = generate("kick", pipeline, seed=6, n=1)[0]              # kick's 2nd motion, seed 5 + 1
    assert np.array_equal(alone.positions, a[4].positions)
    # another seed gives another motion (fixed length, so the comparison cannot pass by a shape difference)
    one = generate(["jump"], pipeline, seed=5, seconds=1.6)[0]
    other = generate(["jump"], pipeline, seed=99, seconds=1.6)[0]
    assert one.positions.shape == other.positions.shape
    assert not np.array_equal(other.positions, one.positions)


def test_end_decides_the_length_without_seconds(pipeline):
    codes = generate_codes(pipeline, ["run", "sit"], [0, 0], backend="pgr2m")
    out = generate(["run", "sit"], pipeline, seed=0)
    for m, n in zip(out, codes.lengths.tolist(), strict=True):
        assert m.positions.shape[0] == 4 * n and 1 <= n <= pipeline.base.config.max_tokens


def test_backends_and_cache_switch(pipeline):
    pg = generate("spin", pipeline, seconds=1.0, greedy=True)[0]
    como = generate("spin", pipeline, seconds=1.0, greedy=True, backend="como")[0]
    assert pg.positions.shape == como.positions.shape
    assert not np.allclose(pg.positions, como.positions)             # residual codes change the motion
    slow = generate("spin", pipeline, seconds=1.0, greedy=True, use_cache=False)[0]
    assert np.allclose(slow.positions, pg.positions, atol=1e-5)
    codes = generate_codes(pipeline, ["spin"], [0], tokens=5)
    assert codes.residual.shape == (1, pipeline.tokenizer.num_stages, 5)


def test_errors_are_input_errors(pipeline):
    with pytest.raises(InputError, match="longer than"):
        generate("walk", pipeline, seconds=60)
    with pytest.raises(InputError, match="backend"):
        generate("walk", pipeline, backend="t2m-gpt")
    with pytest.raises(InputError, match="non-empty"):
        generate(["walk", "  "], pipeline)
    with pytest.raises(InputError, match="no refine"):
        generate("walk", tiny_pipeline(refine=False))
    base_only = generate("walk", tiny_pipeline(refine=False), backend="como", seconds=0.4)[0]
    assert base_only.positions.shape[0] == 8


def test_keyword_prefix_conditions_a_keyword_model():
    torch.manual_seed(1)
    tok = Tokenizer(tokenizer_config("tiny"))
    base = BaseTransformer(dataclasses.replace(BASE_CONFIGS["tiny"], use_keywords=True))
    f = tok.config.feature_dim
    model = TextToMotionModel(tokenizer=tok, base=base, text_encoder=HashedBagOfWords(16), mean=np.zeros(f),
                              std=np.full(f, 0.05))
    plain = generate("a person kicks", model, backend="como", seconds=1.0, greedy=True)[0]
    kw = generate("a person kicks", model, backend="como", seconds=1.0, greedy=True,
                  keywords=[["right leg swings forward", "angry"]])[0]
    assert kw.metadata["keywords"] == ["right leg swings forward", "angry"]
    assert not np.array_equal(plain.positions, kw.positions)
    with pytest.raises(InputError, match="keyword lists"):
        generate(["a", "b"], model, backend="como", keywords=[["x"]])


def test_como_backend_decodes_with_the_como_tokenizer_when_present():
    model = tiny_pipeline(refine=True)
    plain = generate("wave", model, seconds=1.0, greedy=True, backend="como")[0]
    assert plain.metadata["decoder"] == "pgr2m-tokenizer (pose codes only)"
    torch.manual_seed(7)
    model.como_tokenizer = Tokenizer(tokenizer_config("tiny", "como")).eval()
    assert model.decoder_for("como") is model.como_tokenizer and model.decoder_for("pgr2m") is model.tokenizer
    como = generate("wave", model, seconds=1.0, greedy=True, backend="como")[0]
    ours = generate("wave", model, seconds=1.0, greedy=True, backend="pgr2m")[0]
    assert como.metadata["decoder"] == "como-tokenizer" and ours.metadata["decoder"] == "pgr2m-tokenizer"
    assert not np.allclose(como.positions, plain.positions)  # same pose codes, another decoder
    # the CoMo decoder on the same pose codes: decoding them by hand gives the same joints
    from pgr2m.pipeline.generate import DEFAULT_CLEANUP, decode_codes

    codes = generate_codes(model, ["wave"], [0], backend="como", tokens=5, greedy=True)
    joints = decode_codes(model, codes.pose[0], None, "como", cleanup=DEFAULT_CLEANUP)
    assert np.allclose(joints, como.positions, atol=1e-6)
