"""Pose-code editing: specs in words, span edits, clear errors."""

from __future__ import annotations

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.posecodes import CATEGORIES, bins_to_multihot, code_names, multihot_to_bins, parse
from pgr2m.posecodes.editing import apply_edits, edit_multihot, parse_edit_spec


def test_parse_edit_spec_names_every_code():
    # every one of the 392 names parses back to its own (category, bin), in both conventions
    for conv in ("body", "official"):
        for code_id, name in enumerate(code_names(conv)):
            c, b = parse_edit_spec(name, convention=conv)
            assert CATEGORIES[c].code_start + b == code_id, name


def test_parse_edit_spec_forms():
    assert parse_edit_spec("left elbow: straight") == (2, 17)
    assert parse_edit_spec("  Left   Elbow :STRAIGHT ") == (2, 17)
    assert parse_edit_spec("left knee: 3") == (0, 3)
    # a body-true label maps to the mirrored official bin for relX/relZ only
    assert parse_edit_spec("left hand vs right hand sideways: to the left") == (22, 2)
    assert parse_edit_spec("left hand vs right hand sideways: to the left", convention="official") == (22, 0)
    assert parse_edit_spec("left hand vs right hand height: above", convention="official") == (30, 2)


def test_parse_edit_spec_official_names():
    # verbatim official codebook names name official code ids
    assert parse_edit_spec("L-hand vs R-hand distance 1") == (5, 1)
    assert parse_edit_spec("L-elbow angle 17") == parse_edit_spec("left elbow: straight")
    assert parse_edit_spec("L-hand vs R-hand relX at the right of", convention="official") == (22, 0)
    assert parse_edit_spec("L-hand vs R-hand relX at the right of") == (22, 2)  # body: mirrored
    assert parse_edit_spec("L-ankle vs neck relY below") == (31, 0)  # the mislabelled category 31 (knees)


@pytest.mark.parametrize("spec, message", [
    ("left elbow straight", "must look like"),
    ("left elbo: straight", "unknown pose category 'left elbo'.*did you mean: 'left elbow'"),
    ("left elbow: floppy", "unknown label 'floppy'.*valid labels: bent 0-10 deg"),
    ("left foot ground contact: 5", "out of range.*0..1"),
])
def test_parse_edit_spec_errors(spec, message):
    with pytest.raises(InputError, match=message):
        parse_edit_spec(spec)


def test_apply_edits_span(walk_motion):
    bins = parse(walk_motion.positions).bins
    cat, b = parse_edit_spec("left elbow: straight")
    edited = apply_edits(bins, [(cat, b, 20, 40)])
    assert edited is not bins and torch.equal(bins, parse(walk_motion.positions).bins)  # input untouched
    assert (edited[20:40, cat] == 17).all()
    untouched = torch.ones_like(bins, dtype=torch.bool)
    untouched[20:40, cat] = False
    assert torch.equal(edited[untouched], bins[untouched])
    assert (bins[20:40, cat] != 17).any()  # the walk's elbows were bent there: the edit changed something


def test_apply_edits_names_overlap_and_multihot(walk_motion):
    bins = parse(walk_motion.positions).bins
    edited = apply_edits(bins, [("right knee", "straight", 0, 10), ("right knee", "bent 90-100 deg", 5, 10)])
    assert edited[:5, 1].tolist() == [17] * 5 and edited[5:10, 1].tolist() == [9] * 5
    mh = edit_multihot(bins_to_multihot(bins), [("right knee", "straight", 0, 10)])
    assert (mh.sum(-1) == 70).all()
    assert torch.equal(multihot_to_bins(mh)[:10, 1], torch.full((10,), 17))


@pytest.mark.parametrize("edit, message", [
    ((2, 17, 10, 10), r"frames 10:10 are out of range; expected 0 <= start < stop <= 60"),
    ((2, 17, -1, 5), "out of range"),
    ((2, 17, 50, 61), "out of range"),
    ((70, 0, 0, 5), r"category index 70 is out of range; expected 0..69"),
    ((2, 18, 0, 5), r"bin 18 is out of range for 'left elbow'"),
    (("left wing", 0, 0, 5), "unknown pose category"),
    ((2, 17, 0), "must be \\(category, bin, start_frame, stop_frame\\)"),
    ((2, 17, 0.5, 3), "frames must be integers"),
])
def test_apply_edits_errors(walk_motion, edit, message):
    bins = parse(walk_motion.positions[:60]).bins
    with pytest.raises(InputError, match=message):
        apply_edits(bins, [edit])


def test_apply_edits_rejects_bad_bins():
    with pytest.raises(InputError, match=r"\(T, 70\)"):
        apply_edits(torch.zeros(5, 69, dtype=torch.int64), [])
    with pytest.raises(InputError, match=r"\(T, 70\)"):
        apply_edits(torch.zeros(5, 70), [])
