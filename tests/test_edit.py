"""Pose-code editing: span invariants (pose codes, residual codes), residual modes, instruction rules."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pgr2m.base_transformer import BASE_CONFIGS, BaseTransformer
from pgr2m.edit import RULES, Change, edit, instruction_changes, tokenize_motion
from pgr2m.errors import InputError
from pgr2m.generate import TextToMotionModel
from pgr2m.posecodes import multihot_to_bins
from pgr2m.posecodes.editing import resolve_category
from pgr2m.refine_transformer import REFINE_CONFIGS, RefineTransformer
from pgr2m.text_encoder import HashedBagOfWords
from pgr2m.tokenizer import Tokenizer, tokenizer_config


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    tok = Tokenizer(tokenizer_config("tiny"))
    ref = RefineTransformer(dataclasses.replace(REFINE_CONFIGS["tiny"], num_stages=tok.config.num_stages,
                                                codebook_size=tok.config.codebook_size))
    f = tok.config.feature_dim
    return TextToMotionModel(tokenizer=tok, base=BaseTransformer(BASE_CONFIGS["tiny"]), refine=ref,
                             text_encoder=HashedBagOfWords(16), mean=np.zeros(f), std=np.full(f, 0.05))


@pytest.fixture(scope="module")
def source(wave_motion, model):
    return tokenize_motion(wave_motion.with_metadata(text="a person waves"), model)


def test_tokenize_motion(source, wave_motion):
    tl = (wave_motion.positions.shape[0] - 1) // 4
    assert source.pose.shape == (min(tl, 12), 392) and source.pose.sum(-1).eq(70).all()
    assert source.residual.shape == (2, source.pose.shape[0]) and source.text == "a person waves"


def test_pose_codes_change_only_inside_and_residuals_outside_stay_identical(source, model):
    cat = resolve_category("left elbow")
    res = edit(source, model, frames=(12, 28), changes=["left elbow: straight", "left knee: 3"])
    inside = torch.zeros(source.pose.shape[0], dtype=torch.bool)
    inside[3:7] = True
    assert (res.report.token_start, res.report.token_stop) == (3, 7)
    assert torch.equal(res.pose[~inside], source.pose[~inside])
    bins = multihot_to_bins(res.pose)
    assert torch.all(bins[inside, cat] == 17) and torch.all(bins[inside, 0] == 3)
    assert torch.equal(res.residual[:, ~inside], source.residual[:, ~inside])      # bit-identical outside
    assert res.report.residual_codes_changed == int((res.residual != source.residual).sum())
    assert res.motion.positions.shape == res.reconstruction.positions.shape
    assert res.report.pose_codes_changed > 0 and res.report.moved_inside_m > 0
    assert np.isfinite([res.report.moved_inside_m, res.report.moved_outside_m]).all()
    assert res.motion.metadata["edit"]["frames"] == [12, 28] and "moved" in res.report.summary()


def test_residual_modes(source, model):
    keep = edit(source, model, frames=(0, 8), changes=["right elbow: straight"], residual="keep")
    assert torch.equal(keep.residual, source.residual)
    drop = edit(source, model, frames=(0, 8), changes=["right elbow: straight"], residual="drop")
    assert drop.residual is None
    a = edit(source, model, frames=(8, 20), changes=["right knee: 0"], seed=1, greedy=False)
    b = edit(source, model, frames=(8, 20), changes=["right knee: 0"], seed=1, greedy=False)
    assert np.array_equal(a.motion.positions, b.motion.positions)


def test_a_no_op_edit_changes_nothing(source, model):
    cat = resolve_category("left knee")
    current = int(multihot_to_bins(source.pose)[2, cat])
    res = edit(source, model, frames=(8, 12), changes=[Change(cat, current)], residual="keep")
    assert res.report.pose_codes_changed == 0
    assert np.array_equal(res.motion.positions, res.reconstruction.positions)


def test_shifts_clamp_to_the_category_range(source, model):
    cat = resolve_category("left knee")
    res = edit(source, model, changes=[Change(cat, None, -40)], residual="keep")
    assert torch.all(multihot_to_bins(res.pose)[:, cat] == 0)


def test_instruction_rules():
    up = instruction_changes("Raise the left arm")
    assert {(c.category, c.bin) for c in up} == {(resolve_category("left hand vs left shoulder height"), 2),
                                                (resolve_category("left wrist vs neck height"), 2)}
    knees = instruction_changes("bend the knees more")
    assert sorted(c.category for c in knees) == [0, 1] and all(c.shift == -6 for c in knees)
    less = instruction_changes("bend the right knee less")
    assert [(c.category, c.shift) for c in less] == [(1, 3)]
    close = instruction_changes("keep the hands closer to the body")
    assert len(close) == 4 and {c.category for c in close} >= {8, 10}
    with pytest.raises(InputError, match="no editing rule"):
        instruction_changes("do a backflip")
    assert len({r.name for r in RULES}) == len(RULES)


def test_instruction_edit_and_bad_input(source, model):
    res = edit(source, model, frames=(0, 16), instruction="raise the right arm")
    bins = multihot_to_bins(res.pose)
    assert torch.all(bins[:4, resolve_category("right hand vs right shoulder height")] == 2)
    with pytest.raises(InputError, match="nothing to edit"):
        edit(source, model, frames=(0, 4))
    with pytest.raises(InputError, match="not a span"):
        edit(source, model, frames=(20, 10), changes=["left knee: 1"])
    with pytest.raises(InputError, match="unknown pose category"):
        edit(source, model, changes=["left tentacle: 1"])


def test_every_rule_is_documented():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "editing.md").read_text()
    for rule in RULES:
        assert f"| {rule.name} |" in doc, rule.name
