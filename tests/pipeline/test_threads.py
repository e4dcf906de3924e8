"""Thread counts per generation stage (pgr2m.pipeline.threads): the plan, the stage context, and that the thread
count does not change what generate() makes."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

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
from pgr2m.pipeline.threads import MIN_STEP_WIDTH, STAGES, ThreadPlan, idle_cores, stage_threads, usable_cores


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_fixed_plan_caps_at_the_usable_cores_and_rejects_bad_counts():
    assert ThreadPlan(1).count("base", 32, 1024) == 1
    assert ThreadPlan(10_000).count("base") == usable_cores()
    assert ThreadPlan(10_000).count("decode", 10_000, 10_000) == 1      # always one thread (SINGLE_THREAD)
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


def test_a_stage_stepping_through_numpy_gives_blas_the_threads_and_torch_one():
    torch.set_num_threads(1)
    blas_before = _blas_threads()
    with stage_threads(ThreadPlan(usable_cores()), "base", 1, 256, numpy_rows=True) as n:
        assert n == (1 if usable_cores() > 1 else usable_cores()) and torch.get_num_threads() == n
        assert all(t == usable_cores() for t in _blas_threads())     # the two pools never both above one
    with stage_threads(ThreadPlan(), "base", 1, MIN_STEP_WIDTH - 1, numpy_rows=True):
        assert all(t == 1 for t in _blas_threads())                  # too narrow to gain from a second thread
    assert ThreadPlan().blas_count("base", MIN_STEP_WIDTH) in range(1, usable_cores() + 1)
    assert ThreadPlan(3).blas_count("base") == min(3, usable_cores())
    with pytest.raises(InputError, match="unknown stage"):
        ThreadPlan().blas_count("render")
    assert torch.get_num_threads() == 1 and _blas_threads() == blas_before


def _model(width: int | None = None) -> TextToMotionModel:
    """A random small model; ``width``: its Transformers that wide, with two layers each."""
    torch.manual_seed(0)
    tok = Tokenizer(tokenizer_config("small"))
    sizes = {} if width is None else {"width": width, "layers": 2}
    base = BaseTransformer(dataclasses.replace(BASE_CONFIGS["small"], cond_dim=64, cond_len=4, **sizes))
    ref = RefineTransformer(dataclasses.replace(REFINE_CONFIGS["small"], cond_dim=64, cond_len=4,
                                                num_stages=tok.config.num_stages,
                                                codebook_size=tok.config.codebook_size, **sizes))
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


@pytest.mark.skipif(usable_cores() < 2, reason="needs two usable cores to run NumPy's BLAS on two threads")
def test_a_wide_batch_one_motion_is_bit_identical_with_blas_on_one_and_two_threads():
    model = _model(width=MIN_STEP_WIDTH)              # its cached steps give NumPy's BLAS the threads
    one = generate(["a person waves"], model, seconds=1.6, seed=2, threads=1)
    two = generate(["a person waves"], model, seconds=1.6, seed=2, threads=2)
    assert np.array_equal(one[0].positions, two[0].positions)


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


def test_a_blas_loaded_after_the_first_stage_is_limited_in_later_stages():
    # A fresh process, so the first stage runs before SciPy (which brings its own BLAS) is imported, as
    # generate does before the renderer imports SciPy.
    script = (
        "import json\n"
        "import numpy\n"
        "from threadpoolctl import threadpool_info\n"
        "from pgr2m.pipeline.threads import ThreadPlan, stage_threads\n"
        "with stage_threads(ThreadPlan(1), 'decode'):\n"
        "    pass\n"
        "before = {p['filepath'] for p in threadpool_info() if p['user_api'] == 'blas'}\n"
        "import scipy.linalg\n"
        "with stage_threads(ThreadPlan(1), 'decode'):\n"
        "    inside = [(p['filepath'], p['num_threads']) for p in threadpool_info() if p['user_api'] == 'blas']\n"
        "print(json.dumps({'new': [f for f, _ in inside if f not in before], 'inside': inside}))\n")
    env = {k: v for k, v in os.environ.items() if not k.endswith("NUM_THREADS")}    # BLAS free to use more
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True)
    seen = json.loads(out.stdout)
    if not seen["new"]:
        pytest.skip("SciPy uses NumPy's BLAS here, so no BLAS is loaded after the first stage")
    assert all(n == 1 for _, n in seen["inside"]), seen["inside"]
