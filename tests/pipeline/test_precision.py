"""precision="int8" (pgr2m.model.int8 in the base and refine Transformers): close to fp32, deterministic,
recorded, reachable from every command that generates; precision="fp32" is the default bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tiny_models import tiny_pipeline
from torch import nn

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import TOKEN_DIM
from pgr2m.model.int8 import Int8Linear, int8_available
from pgr2m.pipeline.bundle import default_model_path
from pgr2m.pipeline.generate import PRECISIONS, TextToMotionModel, generate, generate_codes

pytestmark = pytest.mark.skipif(int8_available() is not None, reason=str(int8_available()))
needs_default = pytest.mark.skipif(default_model_path() is None, reason="no built-in default model")


@pytest.fixture(scope="module")
def tiny():
    return tiny_pipeline()


@pytest.fixture(scope="module")
def small():
    if default_model_path() is None:
        pytest.skip("no built-in default model")
    return TextToMotionModel.load(default_model_path())


def test_fp32_is_the_default_bit_for_bit_and_int8_is_recorded(tiny):
    default = generate(["jump", "kick"], tiny, seed=5, n=2)
    fp32 = generate(["jump", "kick"], tiny, seed=5, n=2, precision="fp32")
    for a, b in zip(default, fp32, strict=True):
        assert np.array_equal(a.positions, b.positions)
        assert a.metadata["precision"] == b.metadata["precision"] == "fp32"
    int8 = generate(["jump", "kick"], tiny, seed=5, n=2, precision="int8")
    assert all(m.metadata["precision"] == "int8" and np.isfinite(m.positions).all() for m in int8)
    assert all(m.metadata["model_hash"] == default[0].metadata["model_hash"] for m in int8)   # same weights
    again = generate(["jump", "kick"], tiny, seed=5, n=2)        # converting left the fp32 model as it was
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(default, again, strict=True))
    assert isinstance(tiny.base.blocks[0].mlp[0], nn.Linear)


def test_int8_is_deterministic_and_made_once(tiny):
    q = tiny.with_precision("int8")
    assert tiny.with_precision("int8") is q and q.with_precision("int8") is q and q.precision == "int8"
    assert tiny.with_precision(None) is tiny and tiny.with_precision("fp32") is tiny
    assert all(not isinstance(m, nn.Linear) for m in (*q.base.modules(), *q.refine.modules()))
    assert isinstance(q.base.head, Int8Linear) and q.tokenizer is tiny.tokenizer
    a = generate(["wave"], q, seed=2, n=3)
    b = generate(["wave"], tiny, seed=2, n=3, precision="int8")
    fresh = tiny_pipeline().with_precision("int8")                 # quantising the same weights again
    c = generate(["wave"], fresh, seed=2, n=3)
    for x, y, z in zip(a, b, c, strict=True):
        assert np.array_equal(x.positions, y.positions) and np.array_equal(x.positions, z.positions)


def test_unknown_precisions_are_input_errors_naming_the_choices(tiny):
    for call in (lambda: generate("jump", tiny, precision="bf16"),
                 lambda: generate_codes(tiny, ["jump"], [0], precision="int4"),
                 lambda: tiny.with_precision("fp16"),
                 lambda: TextToMotionModel.load("default", precision="half")):
        with pytest.raises(InputError, match=r"precision .* unknown; expected one of \['fp32', 'int8'\]"):
            call()
    with pytest.raises(InputError, match="already int8; load it again"):
        tiny.with_precision("int8").with_precision("fp32")
    assert PRECISIONS == ("fp32", "int8")


@needs_default
def test_int8_default_model_stays_close_to_fp32(small):
    """Teacher-forced base logits and refine codes from the same pose codes: int8 within a few percent."""
    q = small.with_precision("int8")
    texts = ["a person walks forward", "a person waves the right hand", "a person sits down"]
    codes = generate_codes(small, texts, [0, 1, 2], greedy=True, tokens=15)
    cond = small.prefix(texts, None, small.base.config)
    rows = F.pad(codes.pose.float(), (0, TOKEN_DIM - codes.pose.shape[-1]))
    with torch.no_grad():
        want, got = small.base(cond.vectors, cond.mask, rows[:, :-1]), q.base(cond.vectors, cond.mask, rows[:, :-1])
    assert float((got - want).norm() / want.norm()) < 0.05           # measured 0.008
    assert float(((got > 0) == (want > 0)).float().mean()) > 0.98    # the same codes chosen (measured 0.999)
    rc = small.prefix(texts, None, small.refine.config)
    ra = small.refine.predict(rc.vectors, rc.mask, codes.pose, codes.lengths)     # (B, S, T′) fp32 codes
    # teacher-forced stage by stage on the fp32 codes (free-running, one differing code changes every later
    # stage's input: 0.84 of the codes agreed so on this model, 0.975 on an earlier one)
    valid = torch.arange(ra.shape[-1])[None] < codes.lengths[:, None]              # (B, T′)
    same = []
    with torch.no_grad():
        for stage in range(small.refine.config.num_stages):
            st = torch.full((len(texts),), stage, dtype=torch.long)
            la = small.refine(rc.vectors, rc.mask, codes.pose, ra, st, codes.lengths)
            lb = q.refine(rc.vectors, rc.mask, codes.pose, ra, st, codes.lengths)
            same.append((la.argmax(-1) == lb.argmax(-1))[valid])
    agree = float(torch.cat(same).float().mean())
    assert agree > 0.9, agree                                        # measured 0.944
    # free-running, one differing code makes a walk's path drift apart (2 s, greedy, the bundle's guidance: 5 cm
    # mean per coordinate on the walk), so the free-running check is on the in-place wave (measured 3 mm)
    a = generate(texts[1:2], small, seed=0, seconds=2, greedy=True)[0]
    b = generate(texts[1:2], small, seed=0, seconds=2, greedy=True, precision="int8")[0]
    assert np.isfinite(b.positions).all() and np.abs(a.positions - b.positions).mean() < 0.02   # metres


def test_edit_and_evaluation_generator_take_the_precision(tiny, walk_motion):
    from pgr2m.evaluation.protocol import model_generator
    from pgr2m.pipeline.edit import edit

    feats = model_generator(tiny, precision="int8")(["a person walks"], [0])
    assert np.isfinite(feats[0]).all()
    with pytest.raises(InputError, match="expected one of"):
        model_generator(tiny, precision="int16")
    res = edit(walk_motion, tiny, frames=(10, 30), changes=["left elbow: straight"], precision="int8")
    assert res.motion.metadata["precision"] == "int8"
    with pytest.raises(InputError, match="expected one of"):
        edit(walk_motion, tiny, frames=(10, 30), changes=["left elbow: straight"], precision="bf16")


@needs_default
def test_cli_precision_reaches_the_pipeline_and_is_recorded(tmp_path):
    from pgr2m.cli import main
    from pgr2m.motion import Motion

    for p in PRECISIONS:
        out = tmp_path / p
        assert main(["generate", "a person walks forward", "--seconds", "1", "--out", str(out), "--quiet",
                     "--precision", p]) == 0
        (npz,) = out.glob("*.npz")
        assert Motion.load(npz).metadata["precision"] == p
        log = json.loads((out / "generate.json").read_text())
        assert log["runs"][-1]["options"]["precision"] == p and log["runs"][-1]["motions"][0]["precision"] == p
    with pytest.raises(SystemExit):
        main(["generate", "a person walks", "--out", str(tmp_path / "x"), "--precision", "bf16"])
