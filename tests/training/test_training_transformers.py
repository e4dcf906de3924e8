"""Base and refine training as library functions (no CLI): tiny models on procedural clips, same as the CLI."""

from __future__ import annotations

import json

import pytest
import torch
from tiny_dataset import write_dataset

from pgr2m.errors import InputError
from pgr2m.model.checkpoint import load_checkpoint, save_checkpoint
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.training.transformers import recipe_for, train_base, train_refine


def test_train_base_and_refine_from_python(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # relative paths, as a user in their project folder would give them
    write_dataset(tmp_path / "data")
    torch.manual_seed(0)
    cfg = tokenizer_config("tiny")
    save_checkpoint(tmp_path / "tok" / "best", Tokenizer(cfg), cfg, kind="tokenizer")
    base = train_base("data", "tok", "base", config="tiny", steps=6, progress=False)
    assert base.step == 6 and base.best is not None and (tmp_path / "base" / "best" / "config.json").is_file()
    refine = train_refine("data", "tok", "base", "refine", config="tiny", steps=4, progress=False)
    assert refine.step == 4
    ck = load_checkpoint(tmp_path / "refine" / "last")
    assert ck.kind == "refine_transformer" and ck.extra["base_relative"] == "../base/best"
    # a run records the paths as given and relative ones, never this machine's absolute ones
    for run in ("base", "refine"):
        doc = (tmp_path / run / "last" / "config.json").read_text()
        assert str(tmp_path) not in doc, run
        assert json.loads(doc)["extra"]["data"] == "data"


def test_recipe_overrides_and_unknown_config():
    r = recipe_for("base", "small", steps=10, lr=None)
    assert r.steps == 10 and r.lr == recipe_for("base", "small").lr
    with pytest.raises(InputError, match="no base recipe 'huge'"):
        recipe_for("base", "huge")
    with pytest.raises(InputError, match="cond_drop"):
        train_base("nowhere", "nowhere", "out", cond_drop=1.5)
    with pytest.raises(InputError, match="cond_drop"):
        train_refine("nowhere", "nowhere", "nowhere", "out", cond_drop=-0.1)


def test_steps_mean_the_same_for_every_trainer():
    """``--steps`` keeps the learning-rate schedule's shape in the tokenizer, base/refine and evaluator trainers."""
    from pgr2m.training.evaluator import TRAIN_CONFIGS as EVALUATOR
    from pgr2m.training.loop import with_steps
    from pgr2m.training.tokenizer import TRAIN_CONFIGS as TOKENIZER
    from pgr2m.training.transformers import RECIPES

    for recipe in (TOKENIZER["small"], EVALUATOR["small"], RECIPES[("base", "small")], RECIPES[("refine", "small")]):
        half = with_steps(recipe, recipe.steps // 2)
        assert half.steps == recipe.steps // 2
        assert [m / half.steps for m in half.milestones] == pytest.approx(
            [m / recipe.steps for m in recipe.milestones], abs=1e-3)
        assert half.warmup_steps <= max(1, half.steps // 10) and half.checkpoint_every <= half.steps
        assert with_steps(recipe, None) is recipe
    assert recipe_for("base", "small", steps=3500).milestones == (3000,)
    with pytest.raises(InputError, match="steps must be ≥ 1"):
        with_steps(RECIPES[("base", "small")], 0)
