"""Thread counts per generation stage (pgr2m.pipeline.threads): the plan, the stage context, and that the thread
count does not change what generate() makes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import BASE_CONFIGS, BaseTransformer
from pgr2m.model.refine_transformer import REFINE_CONFIGS, RefineTransformer
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.pipeline.generate import TextToMotionModel, generate
from pgr2m.pipeline.threads import STAGES, ThreadPlan, idle_cores, stage_threads, usable_cores


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_fixed_plan_caps_at_the_usable_cores_and_rejects_bad_counts():
    assert ThreadPlan(1).count("base", 32, 1024) == 1
    assert ThreadPlan(10_000).count("decode") == usable_cores()
    for bad in (0, -2, 1.5, "2"):
        with pytest.raises(InputError, match="threads must be"):
            ThreadPlan(bad)
    with pytest.raises(InputError, match="unknown stage"):
        ThreadPlan().count("render")


def test_automatic_plan_gives_small_work_one_thread_and_never_more_than_idle_cores():
    plan = ThreadPlan()
    assert plan.count("joints", 10_000, 10_000) == 1          # ops too small to split: never more than one
    assert plan.count("base", 1, 256) == 1                    # a batch-1 step of a small model
    assert 1 <= idle_cores() <= usable_cores()
    assert 1 <= plan.count("base", 32, 1024) <= usable_cores()
    assert set(STAGES) == {"text_encoder", "base", "refine", "decode", "joints", "cleanup"}


def test_stage_threads_sets_torch_and_blas_then_restores_them():
    torch.set_num_threads(1)
    blas_before = _blas_threads()
    timings: dict[str, float] = {}
    with stage_threads(ThreadPlan(usable_cores()), "base", timings=timings) as n:
        assert n == usable_cores() and torch.get_num_threads() == n
        assert all(t == 1 for t in _blas_threads())          # NumPy's BLAS never competes with torch's pool
    with stage_threads(ThreadPlan(1), "base", timings=timings):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 1 and _blas_threads() == blas_before
    assert set(timings) == {"base"} and timings["base"] >= 0


def _model() -> TextToMotionModel:
    torch.manual_seed(0)
    tok = Tokenizer(tokenizer_config("small"))
    base = BaseTransformer(dataclasses.replace(BASE_CONFIGS["small"], cond_dim=64, cond_len=4))
    ref = RefineTransformer(dataclasses.replace(REFINE_CONFIGS["small"], cond_dim=64, cond_len=4,
                                                num_stages=tok.config.num_stages,
                                                codebook_size=tok.config.codebook_size))
    f = tok.config.feature_dim
    return TextToMotionModel(tokenizer=tok, base=base, refine=ref, text_encoder=HashedBagOfWords(64),
                             mean=np.zeros(f), std=np.full(f, 0.05))


def test_generation_is_bit_identical_on_one_and_two_threads_and_times_every_stage():
    model = _model()
    texts = ["a person waves", "someone walks forward and turns"]
    timings: dict[str, float] = {}
    one = generate(texts, model, seconds=1.6, seed=4, threads=1, timings=timings)
    two = generate(texts, model, seconds=1.6, seed=4, threads=2)
    auto = generate(texts, model, seconds=1.6, seed=4)
    for a, b, c in zip(one, two, auto, strict=True):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.positions, c.positions)
    assert set(timings) == {"text_encoder", "base", "refine", "decode", "joints"}
    assert all(v > 0 for v in timings.values())


def test_cli_rejects_a_bad_thread_count_and_recipes_take_threads(tmp_path, capsys):
    from pgr2m.cli import main
    from pgr2m.recipe import load_recipe
    from pgr2m.recipe.schema import RecipeError

    for cmd in (["generate", "a person waves"], ["recipe", "run", "x.toml"]):
        with pytest.raises(SystemExit) as exc:
            main(cmd + ["--out", str(tmp_path), "--threads", "0"])
        assert exc.value.code == 2
        assert "threads ≥ 1" in capsys.readouterr().err
    text = "[recipe]\nname = \"t\"\nthreads = 1\n\n[[job]]\nname = \"walk\"\nprocedural = \"walk\"\noutputs = [\"bvh\"]\n"
    (tmp_path / "ok.toml").write_text(text)
    assert load_recipe(tmp_path / "ok.toml").threads == 1
    (tmp_path / "bad.toml").write_text(text.replace("threads = 1", "threads = 0"))
    with pytest.raises(RecipeError, match="threads"):
        load_recipe(tmp_path / "bad.toml")
