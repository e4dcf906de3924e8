"""The recipe key ``precision`` and ``recipe run --precision``: validated, part of the input key, recorded."""

from __future__ import annotations

import json

import pytest
from tiny_models import tiny_pipeline

import pgr2m.recipe as recipe_pkg
import pgr2m.recipe.runner as runner_mod
from pgr2m.cli import main
from pgr2m.errors import InputError
from pgr2m.model.int8 import int8_available
from pgr2m.recipe import RecipeError, load_recipe, run_recipe

JOB = """
[[job]]
name = "walk"
procedural = "walk"
seconds = 1.0
size = "160x120"
outputs = ["png"]
"""


def _recipe(tmp_path, head: str = ""):
    path = tmp_path / "r.toml"
    path.write_text((f"[recipe]\n{head}\n" if head else "") + JOB)
    return path


def test_precision_key_is_validated_and_defaults_to_fp32(tmp_path):
    assert load_recipe(_recipe(tmp_path)).precision == "fp32"
    assert load_recipe(_recipe(tmp_path, 'precision = "int8"')).precision == "int8"
    with pytest.raises(RecipeError) as info:
        load_recipe(_recipe(tmp_path, 'precision = "bf16"'))
    assert isinstance(info.value, InputError)
    assert "precision = 'bf16'" in str(info.value) and "expected one of fp32, int8" in str(info.value)
    with pytest.raises(InputError, match=r"expected one of \['fp32', 'int8'\]"):
        run_recipe(_recipe(tmp_path), tmp_path / "out", precision="int4")


def test_precision_is_part_of_the_input_key_and_the_job_record(tmp_path):
    path, out = _recipe(tmp_path), tmp_path / "out"
    (first,) = run_recipe(path, out)
    assert first.status == "done" and first.record["precision"] == "fp32"
    (int8,) = run_recipe(path, out, precision="int8")           # other outputs: made again, not "up to date"
    assert int8.status == "done" and int8.record["precision"] == "int8"
    assert int8.record["input_key"] != first.record["input_key"]
    assert json.loads((out / "walk" / "job.json").read_text())["precision"] == "int8"
    (back,) = run_recipe(path, out)
    assert back.record["input_key"] == first.record["input_key"]    # fp32 keys are unchanged by the option
    (head,) = run_recipe(_recipe(tmp_path, 'precision = "int8"'), out)
    assert head.record["precision"] == "int8"
    assert runner_mod._PRECISION == ["fp32"]                    # put back after the run


@pytest.mark.skipif(int8_available() is not None, reason=str(int8_available()))
def test_runner_loads_models_at_the_run_precision(monkeypatch):
    from pgr2m.pipeline.generate import TextToMotionModel

    model = tiny_pipeline()
    monkeypatch.setattr(TextToMotionModel, "load", classmethod(lambda cls, path, **kw: model))
    monkeypatch.setattr(runner_mod, "_MODELS", {})
    monkeypatch.setattr(runner_mod, "_PRECISION", ["int8"])
    assert runner_mod._model("some/run").precision == "int8"
    monkeypatch.setattr(runner_mod, "_PRECISION", ["fp32"])
    assert runner_mod._model("some/run") is model


def test_cli_flag_reaches_run_recipe(tmp_path, monkeypatch):
    seen = {}

    def fake_run(recipe, out, **kw):
        seen.update(kw)
        return []

    monkeypatch.setattr(recipe_pkg, "run_recipe", fake_run)
    assert main(["recipe", "run", str(_recipe(tmp_path)), "--out", str(tmp_path / "o"), "--precision", "int8"]) == 0
    assert seen["precision"] == "int8"
    assert main(["recipe", "run", str(_recipe(tmp_path)), "--out", str(tmp_path / "o")]) == 0
    assert seen["precision"] is None                           # the recipe's own key (or fp32) then decides
