"""Pose-code editing: span invariants (pose codes, residual codes), residual modes, instruction rules."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import torch
from tiny_models import tiny_pipeline

from pgr2m.errors import InputError
from pgr2m.pipeline.continuation import JOIN_SECONDS
from pgr2m.pipeline.edit import RULES, Change, SourceCodes, edit, parse_instruction, tokenize_motion
from pgr2m.pipeline.locomotion import locomote, turn_y
from pgr2m.pipeline.pose_moves import PoseMove, move_joints, moved_categories
from pgr2m.posecodes import CATEGORIES, multihot_to_bins, parse
from pgr2m.posecodes.editing import parse_edit_spec, resolve_category


@pytest.fixture(scope="module")
def model():
    return tiny_pipeline()


@pytest.fixture(scope="module")
def source(wave_motion, model):
    return tokenize_motion(wave_motion.with_metadata(text="a person waves"), model)


def test_tokenize_motion(source, wave_motion):
    tl = (wave_motion.positions.shape[0] - 1) // 4
    assert source.pose.shape == (min(tl, 12), 392) and source.pose.sum(-1).eq(70).all()
    assert source.residual.shape == (2, source.pose.shape[0]) and source.text == "a person waves"


def test_pose_codes_change_only_inside_and_residuals_outside_stay_identical(source, model, wave_motion):
    cat = resolve_category("left elbow")
    src = wave_motion.with_metadata(text="a person waves")
    res = edit(src, model, frames=(12, 28), changes=["left elbow: straight", "left knee: 3"])
    inside = torch.zeros(source.pose.shape[0], dtype=torch.bool)
    inside[3:7] = True
    assert (res.report.token_start, res.report.token_stop) == (3, 7)
    assert torch.equal(res.pose[~inside], source.pose[~inside])
    bins = multihot_to_bins(res.pose)
    assert torch.all(bins[inside, cat] == 17) and torch.all(bins[inside, 0] == 3)
    assert torch.equal(res.residual[:, ~inside], source.residual[:, ~inside])      # bit-identical outside
    assert res.report.residual_codes_changed == int((res.residual != source.residual).sum())
    before = multihot_to_bins(source.pose)
    assert res.report.pose_codes_changed == int((bins != before).sum()) > 0       # (frame, category) pairs
    assert res.report.pose_codes_changed == int((before[inside, cat] != 17).sum() + (before[inside, 0] != 3).sum())
    assert res.motion.metadata["edit"]["frames"] == [12, 28] and "outside the span" in res.report.summary()


def test_residual_modes(source, model):
    keep = edit(source, model, frames=(0, 8), changes=["right elbow: straight"], residual="keep")
    assert torch.equal(keep.residual, source.residual)
    drop = edit(source, model, frames=(0, 8), changes=["right elbow: straight"], residual="drop")
    assert drop.residual is None
    a = edit(source, model, frames=(8, 20), changes=["right knee: 0"], seed=1, greedy=False)
    b = edit(source, model, frames=(8, 20), changes=["right knee: 0"], seed=1, greedy=False)
    assert np.array_equal(a.motion.positions, b.motion.positions) and torch.equal(a.residual, b.residual)


def test_a_no_op_edit_changes_nothing(wave_motion, model):
    now = int(parse(wave_motion.positions[8:12]).bins[:, resolve_category("left knee")].mode().values)
    res = edit(wave_motion, model, frames=(8, 12), changes=[Change(resolve_category("left knee"), now)],
               residual="keep")
    assert np.abs(res.motion.positions - wave_motion.positions).max() < 1e-5


def test_shifts_clamp_to_the_category_range(source, model):
    cat = resolve_category("left knee")
    res = edit(source, model, changes=[Change(cat, None, -40)], residual="keep")
    assert torch.all(multihot_to_bins(res.pose)[:, cat] == 0)


def _outside_is_the_source(res, src, a, b):
    assert res.motion.positions.shape == src.positions.shape and res.motion.fps == src.fps
    assert np.array_equal(res.motion.positions[:a], src.positions[:a])                    # exactly, bit for bit
    assert np.array_equal(res.motion.positions[b:], src.positions[b:])
    assert res.report.max_outside_change_m == 0.0
    assert not np.array_equal(res.motion.positions[a:b], src.positions[a:b])


def _facing_poses(x):
    """(n, 22, 3) joints about the root along the floor, turned to face +Z."""
    from pgr2m.pipeline.locomotion import heading_rad

    return turn_y(x - x[:, :1] * np.array([1.0, 0.0, 1.0]), -heading_rad(x))


def _outside_follows_the_path(res, src, a, b):
    """A locomotion edit: before the span the source exactly; after it the source carried on along the new path —
    a pace's frames are source frames one for one (from the one the replay reached; past the source's last, its
    own frames again from the loop's frame, or the last one held), a turn's are the source's own frames turned
    about +Y and moved, rigidly."""
    j, s = res.motion.positions.astype(np.float64), src.positions.astype(np.float64)
    assert res.motion.positions.shape == src.positions.shape and res.motion.fps == src.fps
    assert np.array_equal(res.motion.positions[:a], src.positions[:a])
    assert res.report.max_outside_change_m == 0.0
    if b == len(j):
        assert res.report.after_span == ""
        return
    assert res.report.after_span.startswith(f"frames {b}:{len(j)} are the source's")
    if "turned" in res.report.after_span:
        phi = np.radians(_heading(j[b:]) - _heading(s[b:]))
        np.testing.assert_allclose(phi, phi[0], atol=1e-4)                       # one turn, held
        np.testing.assert_allclose(turn_y(j[b:] - j[b:, :1], np.full(len(j) - b, -phi[0])), s[b:] - s[b:, :1],
                                   atol=1e-5)                                     # the source's poses
        step = lambda x: np.linalg.norm(np.diff(x[:, 0], axis=0), axis=-1)     # noqa: E731
        np.testing.assert_allclose(step(j[b - 1:]), step(s[b - 1:]), atol=1e-5)  # its travel, turned
    else:
        k = int(np.argmin(np.abs(s - j[b]).max(axis=(1, 2))))
        assert np.array_equal(res.motion.positions[b], src.positions[k]), k       # a source frame, exactly
        own = len(j) - max(b, k)                                                  # source frames up to its last
        assert np.array_equal(res.motion.positions[b:b + own], src.positions[k:k + own])
        looped = re.search(r"then (\d+) frames of its own frames from (\d+) on, again", res.report.after_span)
        if looped is None:                                                        # its last frame held
            assert np.array_equal(res.motion.positions[b + own:], np.broadcast_to(src.positions[-1], j[b + own:].shape))
        else:                # its own frames again from the loop's frame: the same poses, turned and moved on
            n, first = int(looped.group(1)), int(looped.group(2))
            assert n == len(j) - b - own
            period = len(s) - first
            made = _facing_poses(j[b + own:])
            again = _facing_poses(s[first + np.arange(n) % period])
            settled = int(np.ceil(JOIN_SECONDS * src.fps)) + 1                   # the junction's fade is over
            np.testing.assert_allclose(made[settled:], again[settled:], atol=1e-4)


@pytest.mark.parametrize("span", [(13, 37), (0, 17), (43, 60), (21, 22)])
def test_outside_the_span_the_edit_is_the_source_exactly(walk_motion, model, span):
    """Any span (not a multiple of 4, at the start, at the end, one frame): same frames, fps, world space."""
    src = walk_motion.with_metadata(text="a person walks")
    a, b = span
    res = edit(src, model, frames=span, instruction="raise the left arm")
    _outside_is_the_source(res, src, a, b)
    assert res.before is src and res.motion.metadata["text"] == "a person walks"
    assert (res.report.seam_start_mps is None) == (a == 0)
    assert (res.report.seam_stop_mps is None) == (b == src.num_frames)
    if b - a > 4:                                          # a span long enough to hold: the arm goes all the way up
        up = res.motion.positions[a:b, 20, 1] - res.motion.positions[a:b, 16, 1]
        assert up.max() > 0.45


@pytest.mark.parametrize("cleanup", [False, True])
def test_the_edited_motion_is_a_rigs_so_exports_match_it(walk_motion, model, cleanup):
    """The span's blend of two poses (and its clean-up) bent the rig's joint groups: exports were 0.8 mm off."""
    from pgr2m.geometry.ik import solve_ik
    from pgr2m.geometry.kinematics_np import forward_kinematics_np
    from pgr2m.geometry.realise import realise

    rng = np.random.default_rng(3)                                  # a decoder's kind of shake, on the rig
    shaken = walk_motion.positions + rng.normal(0.0, 0.002, walk_motion.positions.shape).astype(np.float32)
    src = walk_motion.with_metadata(text="a person walks")
    src = dataclasses.replace(src, positions=realise(shaken, src.parents, src.joint_names, src.fps))
    res = edit(src, model, frames=(10, 50), instruction="lean forward and raise the right arm", cleanup=cleanup)
    _outside_is_the_source(res, src, 10, 50)
    m = res.motion
    ik = solve_ik(m.positions, m.parents, m.joint_names, m.fps)
    fk, _ = forward_kinematics_np(ik.local_rotations, ik.translations, tuple(m.parents))
    assert np.linalg.norm(fk - m.positions, axis=-1).max() < 1e-5


def test_seams_are_no_faster_than_the_motion_itself(walk_motion, model):
    src = walk_motion
    for ins in ("raise the left arm", "bend the knees", "lean forward", "keep the hands closer to the body"):
        res = edit(src, model, frames=(15, 45), instruction=ins)
        speed = np.linalg.norm(np.diff(res.motion.positions.astype(np.float64), axis=0), axis=-1).max(-1) * src.fps
        peak = (np.linalg.norm(np.diff(src.positions.astype(np.float64), axis=0), axis=-1).max() * src.fps)
        ramp = np.flatnonzero((res.weights > 0) & (res.weights < 1))
        assert ramp.size > 0 and ramp.min() >= 15 and ramp.max() < 45                     # inside the span
        seams = np.r_[speed[ramp - 1], speed[ramp]]                       # into and out of each ramp frame
        assert res.report.seams_ok and seams.max() <= peak + 1e-4, ins
        assert abs(res.report.source_peak_mps - peak) < 1e-6


def test_a_blend_longer_than_the_span_holds_is_shortened_and_said(walk_motion, model):
    res = edit(walk_motion, model, frames=(15, 45), instruction="raise the left arm", blend=999, cleanup=False)
    assert res.report.blend == 15 and res.motion.metadata["edit"]["blend"] == 15
    assert any(n.startswith("blend 999 was shortened to 15 frames: a transition fits in half the span")
               for n in res.report.notes), res.report.notes
    fits = edit(walk_motion, model, frames=(15, 45), instruction="raise the left arm", blend=6, cleanup=False)
    assert fits.report.blend == 6 and not any(n.startswith("blend ") for n in fits.report.notes)
    end = edit(walk_motion, model, frames=(40, walk_motion.num_frames), instruction="raise the left arm",
               blend=999, cleanup=False)
    assert any("fits in the span," in n for n in end.report.notes), end.report.notes


def test_a_span_that_is_all_transition_says_so_when_it_falls_short(walk_motion, model):
    # "left elbow 102 → 166 deg, reached 0 %" on a 10-frame span with a 5-frame blend each side said only that
    res = edit(walk_motion, model, frames=(20, 26), changes=["left elbow: bent 90-100 deg"], cleanup=False)
    assert res.weights[20:26].max() < 1.0
    short = [n for n in res.report.notes if "reached only" in n]
    assert short and "the span (6 frames) is all transition (a 3-frame blend" in short[0], res.report.notes


def test_a_cleaned_span_keeps_its_seams_within_the_motion_s_peak(walk_motion, model):
    """The span's clean-up fades into the kept frames; it must not make a seam faster than the motion's peak."""
    src = walk_motion.with_metadata(text="a person walks")
    peak = np.linalg.norm(np.diff(src.positions.astype(np.float64), axis=0), axis=-1).max() * src.fps
    for ins in ("raise the left arm", "bend the knees", "lift the left foot"):
        plain = edit(src, model, frames=(15, 45), instruction=ins)
        res = edit(src, model, frames=(15, 45), instruction=ins, cleanup=True)
        _outside_is_the_source(res, src, 15, 45)
        speed = np.linalg.norm(np.diff(res.motion.positions.astype(np.float64), axis=0), axis=-1).max(-1) * src.fps
        assert res.report.seams_ok == plain.report.seams_ok, ins
        if plain.report.seams_ok:
            assert speed.max() <= peak + 1e-4, ins


@pytest.mark.parametrize("spec", ["left hand vs left shoulder height: above", "left foot ground contact: off the ground"])
def test_label_seams_are_no_faster_than_the_source(spec, walk_motion, model):
    """Labels solved frame by frame on a walk (the hand over the shoulder, a foot off the ground) made the limb
    jitter faster than the walk itself, and then no blend kept the seams under the source's peak."""
    src = walk_motion
    res = edit(src, model, frames=(12, 40), changes=[spec])
    speed = np.linalg.norm(np.diff(res.motion.positions.astype(np.float64), axis=0), axis=-1).max(-1) * src.fps
    peak = np.linalg.norm(np.diff(src.positions.astype(np.float64), axis=0), axis=-1).max() * src.fps
    ramp = np.flatnonzero((res.weights > 0) & (res.weights < 1))
    seams = np.r_[speed[ramp - 1], speed[ramp]]
    assert seams.max() <= peak + 1e-4 and res.report.seams_ok, (spec, seams.max(), peak)
    assert res.report.effects[-1].reached >= 0.8, res.report.effects[-1]


def test_any_frame_rate_is_kept_and_the_resampling_for_the_codes_is_said(walk_motion, model):
    src = walk_motion.resampled(24.0).with_metadata(text="a person walks")
    res = edit(src, model, frames=(30, 50), instruction="bend the left elbow")
    _outside_is_the_source(res, src, 30, 50)
    assert res.motion.fps == 24.0 and any("24 → 20 fps" in n for n in res.report.notes)
    assert res.report.effects[0].reached >= 0.8


def test_a_bvh_with_its_own_joint_order_and_edits_of_edits(walk_motion, model, tmp_path):
    from pgr2m.data.motion_io import load_motion
    from pgr2m.exporters import export

    bvh = load_motion(export(walk_motion, tmp_path / "walk.bvh"))
    assert bvh.joint_names != walk_motion.joint_names                     # depth-first order
    once = edit(bvh, model, frames=(10, 30), instruction="raise the right arm")
    assert once.motion.joint_names == bvh.joint_names
    _outside_is_the_source(once, bvh, 10, 30)
    twice = edit(once.motion, model, frames=(40, 55), instruction="lean forward")
    assert np.array_equal(twice.motion.positions[10:30], once.motion.positions[10:30])
    assert np.array_equal(twice.motion.positions[:10], bvh.positions[:10])
    assert np.array_equal(twice.motion.positions[55:], bvh.positions[55:])
    assert [e["instruction"] for e in twice.motion.metadata["edits"]] == ["raise the right arm", "lean forward"]
    with pytest.raises(InputError, match="22-joint T2M"):
        edit(walk_motion.__class__(tuple(f"j{i}" for i in range(22)), walk_motion.parents,
                                   walk_motion.positions, 20.0), model, frames=(0, 8), instruction="lean forward")


RULE_WORDS = {
    "raise arm": "raise the left arm", "lower arm": "lower the right arm", "bend knee": "bend the knees",
    "straighten knee": "straighten the right knee", "bend elbow": "bend the left elbow",
    "straighten elbow": "straighten the right arm", "hands closer to body": "keep the hands closer to the body",
    "hands away from body": "hold the arms away from the body", "hands together": "hands together",
    "hands apart": "hands apart", "feet apart": "feet apart", "feet together": "feet together",
    "lift foot": "lift the left foot", "lean forward": "lean forward", "stand upright": "stand upright",
    "turn": "turn left", "walk faster": "walk faster", "walk slower": "walk slower", "stop": "stop",
}


@pytest.mark.parametrize("rule", [r.name for r in RULES])
def test_every_rule_moves_the_body_the_asked_way_and_nothing_else(rule, walk_motion, wave_motion, model):
    src = (wave_motion if rule in ("straighten elbow", "lower arm", "hands together") else walk_motion)
    if rule in ("stand upright", "straighten knee"):               # needs something to undo: a bent source
        src = edit(src, model, instruction="lean forward" if rule == "stand upright" else "bend the right knee",
                   cleanup=False).motion
    res = edit(src, model, frames=(10, 34), instruction=RULE_WORDS[rule], cleanup=False)  # the rule's move alone
    if rule in ("turn", "walk faster", "walk slower", "stop"):
        _outside_follows_the_path(res, src, 10, 34)
    else:
        _outside_is_the_source(res, src, 10, 34)
    assert res.report.effects, rule
    for e in res.report.effects:
        assert np.sign(e.after - e.before) == np.sign(e.target - e.before), (rule, e)
        assert e.reached >= 0.8, (rule, e)
        assert e.others_m < 1e-4, (rule, e)                          # the rest keeps its pose
        if rule not in ("lean forward", "stand upright", "walk faster", "walk slower", "stop"):  # a pace: other poses
            assert abs(e.trunk_deg) < 0.05, (rule, e)                # e.g. a hand move does not deepen a bow


def test_a_standing_foot_stays_where_it_stands_through_the_blends(walk_motion, model):
    """"feet apart" begun mid-step: the foot the walk stands on went w of the way to its wider place while the blend's
    weight rose (2.4 m/s on this walk; 0.5–0.6 m/s on a real take, an audit). It waits for its next step now: no
    standing foot moves faster than the source's own standing feet (+5 cm/s), and the edit still gets there."""
    from pgr2m.pipeline.locomotion import standing_feet

    src = walk_motion.positions.astype(np.float64)
    res = edit(walk_motion, model, frames=(10, 34), instruction="feet apart", cleanup=False)  # the blend's own feet
    out = res.motion.positions.astype(np.float64)
    share = standing_feet(src, walk_motion.fps)[0]                                   # (T, 2) left, right
    for f, foot in enumerate(((7, 10), (8, 11))):                                   # ankle and toe
        stands = (share[1:, f] > 0.5) & (share[:-1, f] > 0.5)
        own = np.linalg.norm(np.diff(src[:, foot][..., [0, 2]], axis=0), axis=-1).max(-1) * walk_motion.fps
        got = np.linalg.norm(np.diff(out[:, foot][..., [0, 2]], axis=0), axis=-1).max(-1) * walk_motion.fps
        assert got[stands].max() <= own[stands].max() + 0.05, (f, got[stands].max(), own[stands].max())
    assert res.report.effects[0].reached >= 0.8, res.report.effects


def test_a_stop_stands_on_both_feet(walk_motion):
    """A stop held the pose its replay reached: mid-stride, one foot in the air (4 of 6 walks, an audit). Its ease
    is now the length nearest the default whose held frame stands on both feet; with no such frame, the default."""
    from pgr2m.pipeline.locomotion import _stop_ease, standing_feet

    j = walk_motion.positions.astype(np.float64).copy()            # (60, 22, 3) at 20 fps
    both = np.zeros(len(j), dtype=bool)
    both[23:31] = True                                             # a double support made at frames 23–30
    for k in (7, 8, 10, 11):                                       # ankles and toes: there low and still,
        j[~both, k, 1] += 0.2                                      # elsewhere 20 cm up and moving
        j[~both, k, 0] += 0.05 * np.arange(len(j))[~both]
        j[both, k] = j[25, k]
    share = standing_feet(j, walk_motion.fps)[0].min(axis=1)
    first = int(np.flatnonzero(share >= 0.5)[0])
    assert 23 <= first <= 25 and (share[first:30] >= 0.5).all() and (share[:first] < 0.5).all()
    e = _stop_ease(j, 18, 6, 40, walk_motion.fps)                  # held frame 18 + e / 2
    assert e % 2 == 0 and 18 + e // 2 == first, (e, first)         # the nearest one standing on both feet
    assert _stop_ease(j, 2, 6, 40, walk_motion.fps) == 6           # none within reach: the default's length


def test_rule_effects_measured_independently(walk_motion, model):
    """The report's numbers checked against plain geometry of the edited frames (held part of 10:50)."""
    j0 = walk_motion.positions.astype(np.float64)
    knee = lambda x: np.degrees(np.arccos(np.clip((_unit(x[:, 1] - x[:, 4]) * _unit(x[:, 7] - x[:, 4])).sum(-1),  # noqa: E731
                                                  -1, 1)))
    res = edit(walk_motion, model, frames=(10, 50), instruction="bend the knees")
    held = res.weights >= 1
    j1 = res.motion.positions.astype(np.float64)
    assert knee(j1[held]).mean() < knee(j0[held]).mean() - 0.8 * 30
    np.testing.assert_allclose(j1[held][:, [7, 8]], j0[held][:, [7, 8]], atol=1e-5)   # feet planted
    res = edit(walk_motion, model, frames=(10, 50), instruction="lift the left foot")
    j1 = res.motion.positions.astype(np.float64)
    held = res.weights >= 1
    assert (j1[held, 7, 1] - j0[held, 7, 1]).mean() > 0.8 * 0.25
    res = edit(walk_motion, model, frames=(10, 50), instruction="lean forward")
    j1 = res.motion.positions.astype(np.float64)
    held = res.weights >= 1
    tilt = lambda x: np.degrees(np.arccos(_unit(x[:, 12] - x[:, 0])[:, 1]))  # noqa: E731
    assert (tilt(j1[held]) - tilt(j0[held])).mean() > 0.8 * 25


@pytest.mark.parametrize("spec", ["left elbow: bent 90-100 deg", "right knee: bent 110-120 deg",
                                  "left hand vs torso depth: in front", "left hand vs left shoulder height: above",
                                  "left hand to right hand distance: 0.0-0.1 m"])
def test_set_labels_land_in_their_bin(spec, walk_motion, model):
    cat, b = parse_edit_spec(spec)
    # the hand from the hip to over the shoulder needs ~0.5 s each side at the walk's own peak speed
    res = edit(walk_motion, model, frames=(8, 52), changes=[spec], cleanup=False)   # the label's move alone
    _outside_is_the_source(res, walk_motion, 8, 52)
    held = res.weights >= 1
    assert held.sum() >= 8 and res.report.seams_ok
    heading = np.eye(3)                                              # the procedural walk faces +Z at frame 0
    bins = parse((res.motion.positions[held] @ heading.T).astype(np.float32)).bins[:, cat].numpy()
    assert (bins == b).mean() >= 0.8, (spec, bins)
    e = res.report.effects[-1]
    # a knee is set as "bend the knee" is: the body sinks over a standing foot and the other leg keeps its own
    # foot where it stands, so the other joints move relative to the root (here at most 2.4 cm)
    assert e.reached >= 0.8 and e.others_m < (0.03 if "knee" in spec else 1e-4), e


def test_set_applies_after_the_instruction(walk_motion, model):
    res = edit(walk_motion, model, frames=(12, 40), instruction="straighten the left arm",
               changes=["left elbow: bent 90-100 deg"])
    held = res.weights >= 1
    v = parse(res.motion.positions[held]).values[:, resolve_category("left elbow")].numpy()
    assert np.all((v > 90) & (v <= 100))


def test_instruction_rules():
    up = parse_instruction("Raise the left arm")
    assert up.changes == [] and up.moves == [PoseMove("arm up", "left")]
    both = parse_instruction("lower the arms")
    assert [(m.kind, m.side) for m in both.moves] == [("arm down", "left"), ("arm down", "right")]
    assert [m.degrees for m in parse_instruction("bend the right elbow more").moves] == [60.0]
    assert [m.degrees for m in parse_instruction("bend the left arm less").moves] == [-30.0]
    assert parse_instruction("bend the knees more").moves == [PoseMove("knees bend", "both", 60.0, 2.0)]
    assert parse_instruction("bend the right knee less").moves == [PoseMove("knee bend", "right", -30.0, 1.0)]
    assert [m.kind for m in parse_instruction("lean forward and keep the feet together").moves] == [
        "feet together", "lean forward"]
    close = parse_instruction("keep the hands closer to the body")
    assert close.changes == [] and [(m.kind, m.side) for m in close.moves] == [("hands in", "left"),
                                                                              ("hands in", "right")]
    assert parse_instruction("hands apart, but only slightly").moves == [PoseMove("hands apart", "both", 0.0, 0.5)]
    with pytest.raises(InputError, match="no editing rule"):
        parse_instruction("do a backflip")
    assert len({r.name for r in RULES}) == len(RULES)
    # what no rule reads is said, not dropped in silence; a "not" is refused (it was made without the "not")
    assert parse_instruction("raise the left arm and do a backflip").ignored == "do backflip"
    assert parse_instruction("hands apart, but only slightly").ignored == ""
    for negated in ("do not raise the left arm", "don't bend the knees", "don\u2019t bend the knees",
                    "you shouldn't raise the left arm", "never lean forward"):
        with pytest.raises(InputError, match="negated instruction"):
            parse_instruction(negated)
    # a constraint no rule reads is said, not refused (nor are words that only end in "nt": "in front")
    assert parse_instruction("raise the left arm without bending the elbow").ignored == "without bending elbow"
    assert parse_instruction("raise the left arm in front").moves == [PoseMove("arm up", "left")]


def test_hands_closer_never_moves_a_hand_out(wave_motion):
    # a hand already within the body radius was pushed out to it (a running hand 0.18 → 0.2 m) and called reached
    from pgr2m.pipeline.pose_moves import BODY_RADIUS_M, move_joints

    j = wave_motion.positions.astype(np.float64).copy()
    axis = 0.5 * (j[:, 0] + j[:, 12])
    off = (j[:, 20] - axis) * [1.0, 0.0, 1.0]
    j[:, 20] -= off * (1.0 - 0.15 / np.linalg.norm(off, axis=-1, keepdims=True))   # the left hand 15 cm out
    r = np.linalg.norm((j[:, 20] - axis) * [1.0, 0.0, 1.0], axis=-1)
    out = move_joints(j, PoseMove("hands in", "left"))
    r2 = np.linalg.norm((out[:, 20] - 0.5 * (out[:, 0] + out[:, 12])) * [1.0, 0.0, 1.0], axis=-1)
    assert (r < BODY_RADIUS_M).any() and np.all(r2 <= r + 1e-6)


def test_straightening_a_standing_knee_raises_the_body_and_keeps_the_foot_on_the_floor(walk_motion):
    """"Straighten the right knee" turned the shin alone: on a walk the straighter leg reached under the floor
    (6.6 cm on the default model's walk; here 6–11 cm) and a standing foot moved forwards, and the clean-up then
    bent the knee back to 31 % of the way. Where the foot stands the body now rises and the leg is solved onto
    the planted ankle; where it swings the knee bends back only as far as keeps the foot above the floor."""
    from pgr2m.pipeline.leg_moves import stance
    from pgr2m.pipeline.limbs import bend_limb, knee_deg

    j = move_joints(walk_motion.positions.astype(np.float64), PoseMove("knees bend", "both", 20.0))  # a bent walk
    out = move_joints(j, PoseMove("knee straight", "right"))
    legs = lambda x: np.linalg.norm(x[:, [4, 7, 5, 8]] - x[:, [1, 4, 2, 5]], axis=-1)  # noqa: E731
    np.testing.assert_allclose(legs(out), legs(j), atol=1e-9)
    for k in (8, 11):                                              # right ankle and ball: not under the floor
        assert out[:, k, 1].min() >= j[:, k, 1].min() - 1e-3, k
    naive = bend_limb(j, (2, 5, 8), np.full(len(j), 175.0), carry=(11,), backwards=True)
    assert naive[:, 11, 1].min() < j[:, 11, 1].min() - 0.05         # (what the shin turned alone did)
    stands = stance(j, "right", float(j[:, [7, 8, 10, 11], 1].min())) == 1.0
    assert stands.sum() >= 10
    np.testing.assert_allclose(out[stands][:, [8, 11]], j[stands][:, [8, 11]], atol=1e-3)   # the foot stays put
    assert np.all(knee_deg(out, "right")[stands] >= 170.0)
    assert np.all(knee_deg(out, "right") >= knee_deg(j, "right") - 0.5)   # never bent further than it was
    assert knee_deg(out, "right").mean() > knee_deg(j, "right").mean() + 15.0
    left = stance(j, "left", float(j[:, [7, 8, 10, 11], 1].min())) == 1.0
    np.testing.assert_allclose(out[left][:, [7, 10]], j[left][:, [7, 10]], atol=3e-3)   # the left foot: where it
    rise = out[:, 0, 1] - j[:, 0, 1]                                                  # stands, kept; where it
    swing = stance(j, "left", float(j[:, [7, 8, 10, 11], 1].min())) == 0.0           # swings, carried up
    np.testing.assert_allclose(out[swing, 7, 1] - j[swing, 7, 1], rise[swing], atol=3e-3)
    assert (out[stands, 0, 1] - j[stands, 0, 1]).min() > 0.03        # the body rose over the standing leg


def test_bending_a_standing_knee_lowers_the_body_instead_of_lifting_the_foot(walk_motion):
    """"Bend the right knee" turned the shin back on every frame: a standing foot left the floor behind the body,
    which then floated over both feet (up to 12 cm, 11–26 frames of 40–60 on walks, an audit). Where the foot
    stands the body now sinks until the leg, 30° more bent, reaches its planted ankle; the other foot is kept."""
    from pgr2m.pipeline.leg_moves import stance
    from pgr2m.pipeline.limbs import bend_limb, knee_deg

    j = walk_motion.positions.astype(np.float64)
    out = move_joints(j, PoseMove("knee bend", "right", 30.0))
    feet = lambda x: x[:, [7, 8, 10, 11], 1].min(-1) - j[:, [10, 11], 1].min()  # noqa: E731  lowest foot joint
    naive = bend_limb(j, (2, 5, 8), knee_deg(j, "right") - 30.0, carry=(11,), backwards=True)
    higher = lambda x: int((feet(x) - feet(j) > 0.01).sum())  # noqa: E731  frames the body is off the floor more
    assert higher(naive) >= 20 and feet(naive).max() > feet(j).max() + 0.04   # (what the shin turned alone did)
    assert higher(out) <= 6 and (feet(out) - feet(j)).max() < 0.05    # only where a step begins or ends
    stands = stance(j, "right", float(j[:, [7, 8, 10, 11], 1].min())) == 1.0
    assert stands.sum() >= 10
    np.testing.assert_allclose(out[stands][:, [8, 11]], j[stands][:, [8, 11]], atol=1e-3)   # the foot stays put
    np.testing.assert_allclose(knee_deg(out, "right")[stands], knee_deg(j, "right")[stands] - 30.0, atol=0.5)
    assert (j[stands, 0, 1] - out[stands, 0, 1]).min() > 0.02         # the body sank over the standing leg


def test_feet_apart_holds_each_standing_foot_where_its_stance_began(wave_motion):
    """"Feet apart" moved each ankle out along the shoulder line of its own frame; that line turns with the trunk
    (at every step of a walk), so a standing foot's new place swept along the floor (a Bandai Namco dash's toes at
    0.27 m/s where the take stands on them, against its own 0.03). Each foot's move is now held through its
    stance: here a figure standing on both feet while its shoulders turn ±10°."""
    j = wave_motion.positions.astype(np.float64).copy()
    t = np.arange(len(j)) / wave_motion.fps
    yaw = np.radians(10.0) * np.sin(2 * np.pi * 1.0 * t)
    mid = 0.5 * (j[:, 16] + j[:, 17])
    for k in (16, 17):                                                     # turn the shoulder line only
        r = j[:, k] - mid
        j[:, k, 0] = mid[:, 0] + np.cos(yaw) * r[:, 0] + np.sin(yaw) * r[:, 2]
        j[:, k, 2] = mid[:, 2] - np.sin(yaw) * r[:, 0] + np.cos(yaw) * r[:, 2]
    out = move_joints(j, PoseMove("feet apart", "both"))
    speed = lambda x: np.linalg.norm(np.diff(x[..., [0, 2]], axis=0), axis=-1) * wave_motion.fps  # noqa: E731
    assert speed(j[:, [7, 8, 10, 11]]).max() < 1e-6                        # the source stands still
    lat = _unit((j[:, 16] - j[:, 17]) * [1, 0, 1])
    assert speed(j[:, 7] + 0.15 * lat).max() > 0.1                         # (its shoulder line's own frame)
    assert speed(out[:, [7, 8, 10, 11]]).max() < 1e-6                      # the moved feet stand still too
    apart = lambda x: np.abs(((x[:, 7] - x[:, 8]) * lat).sum(-1))  # noqa: E731
    assert apart(out).mean() > apart(j).mean() + 0.25                      # and 2 × 15 cm wider


def test_bending_one_knee_standing_on_both_feet_lifts_its_heel(wave_motion):
    """Standing on both feet, sinking the body to bend one knee bent the other as much ("bend the right knee" of a
    figure standing still: right 156° → 131°, left 160° → 133°, a crouch). It lifts the heel about the toe
    instead: the body, the other leg and the toe stay; a walk's short double supports still sink the body."""
    from pgr2m.pipeline.limbs import knee_deg

    j = wave_motion.positions.astype(np.float64)
    out = move_joints(j, PoseMove("knee bend", "right", 30.0), fps=wave_motion.fps)
    bent = knee_deg(j, "right") - knee_deg(out, "right")
    assert bent.mean() > 15.0 and bent.min() > -0.5
    np.testing.assert_allclose(out[:, [0, 1, 2, 3, 4, 7, 10, 12, 15]], j[:, [0, 1, 2, 3, 4, 7, 10, 12, 15]], atol=1e-9)
    np.testing.assert_allclose(out[:, 11], j[:, 11], atol=1e-9)            # the right toe planted
    assert (out[:, 8, 1] - j[:, 8, 1]).min() > 0.01                        # its heel up
    legs = lambda x: np.linalg.norm(x[:, [4, 7, 5, 8]] - x[:, [1, 4, 2, 5]], axis=-1)  # noqa: E731
    np.testing.assert_allclose(legs(out), legs(j), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(out[:, 11] - out[:, 8], axis=-1),
                               np.linalg.norm(j[:, 11] - j[:, 8], axis=-1), atol=1e-9)   # the foot keeps its length


def test_straightening_one_knee_standing_on_both_feet_hikes_its_hip(wave_motion):
    """Standing on both feet, the body rose to straighten one knee only as far as the other leg reached, which
    straightened with it ("straighten the right knee" of "a person stands still": right 157° → 166°, the left
    158° → 167°). The pelvis now rolls about the other hip (a hip hike, a few degrees): the knee reaches its
    target, the other leg, both feet and the trunk's uprightness stay, and every bone keeps its length."""
    from pgr2m.pipeline.limbs import knee_deg

    j = move_joints(wave_motion.positions.astype(np.float64), PoseMove("knees bend", "both", 20.0))  # knees soft
    out = move_joints(j, PoseMove("knee straight", "right"), fps=wave_motion.fps)
    assert knee_deg(j, "right").max() < 165.0
    assert knee_deg(out, "right").min() > 172.0                            # straightened: the target is 175°
    np.testing.assert_allclose(knee_deg(out, "left"), knee_deg(j, "left"), atol=0.5)   # the other knee kept
    np.testing.assert_allclose(out[:, [1, 4, 7, 10, 8, 11]], j[:, [1, 4, 7, 10, 8, 11]], atol=2e-3)  # feet, left leg
    roll = lambda x: np.degrees(np.arcsin((x[:, 2, 1] - x[:, 1, 1]) / np.linalg.norm(x[:, 2] - x[:, 1], axis=-1)))  # noqa: E731
    hiked = roll(out) - roll(j)
    assert hiked.min() > 0.5 and hiked.max() <= 10.0 + 1e-6                 # the right hip up, no more than 10°
    trunk = lambda x: x[:, [6, 9, 12, 15]] - x[:, [3, 6, 9, 12]]  # noqa: E731  spine1 → head: not turned
    np.testing.assert_allclose(trunk(out), trunk(j), atol=1e-9)
    bones = [(0, 1), (0, 2), (0, 3), (1, 4), (4, 7), (7, 10), (2, 5), (5, 8), (8, 11), (12, 16), (16, 18)]
    for a, b in bones:
        np.testing.assert_allclose(np.linalg.norm(out[:, b] - out[:, a], axis=-1),
                                   np.linalg.norm(j[:, b] - j[:, a], axis=-1), atol=1e-9)


def test_a_decoder_pose_that_slides_a_standing_foot_is_not_taken(wave_motion):
    """The decoder's change of "feet together" on a real walk reached its target and slid the feet the walk stood
    on (0.29 m/s); a foot-placing edit takes it only where the standing feet stay as still as the source's."""
    from pgr2m.pipeline.edit_feet import feet_stay

    j = wave_motion.positions.astype(np.float64)
    fps = wave_motion.fps
    assert feet_stay(j, j.copy(), 0, len(j), fps)
    slid = j.copy()
    slid[:, [8, 11], 0] += 0.2 * np.arange(len(j))[:, None] / fps         # the right foot sliding at 0.2 m/s
    assert not feet_stay(j, slid, 0, len(j), fps)
    lifted = j.copy()
    lifted[:, [8, 11], 1] += 0.1                                           # up is no slide
    assert feet_stay(j, lifted, 0, len(j), fps)


def _elbow_deg(joints, side):
    return parse(joints.astype(np.float32)).values[:, resolve_category(f"{side} elbow")].numpy()


def test_pose_moves_keep_bone_lengths_and_do_what_they_say(wave_motion):
    j = wave_motion.positions.astype(np.float64)
    bones = lambda x: np.linalg.norm(x[:, [18, 20, 19, 21]] - x[:, [16, 18, 17, 19]], axis=-1)  # noqa: E731
    for kind in ("arm up", "arm down", "elbow straight", "elbow bend", "hands in", "hands out"):
        for side in ("left", "right"):
            moved = move_joints(j, PoseMove(kind, side, 30.0))
            np.testing.assert_allclose(bones(moved), bones(j), atol=1e-9)
            other = [19, 21] if side == "left" else [18, 20]
            np.testing.assert_array_equal(moved[:, other], j[:, other])          # the other arm stays
            assert np.array_equal(moved[:, :18], j[:, :18])                       # body, head, shoulders stay
    gap = lambda x: np.linalg.norm(x[:, 20] - x[:, 21], axis=-1)  # noqa: E731
    radius = lambda x, w: np.linalg.norm(((x[:, w] - 0.5 * (x[:, 0] + x[:, 12])) * [1, 0, 1]), axis=-1)  # noqa: E731
    for kind, closer in (("hands together", True), ("hands apart", False)):
        moved = move_joints(j, PoseMove(kind, "both"))
        np.testing.assert_allclose(bones(moved), bones(j), atol=1e-9)
        assert np.all((gap(moved) < gap(j) - 1e-3) if closer else (gap(moved) > gap(j) + 1e-3)), kind
    inward = move_joints(j, PoseMove("hands in", "left"))
    assert np.all(radius(inward, 20) <= np.maximum(radius(j, 20), 0.2) + 1e-6)
    assert np.all(radius(move_joints(j, PoseMove("hands out", "right")), 21) >= radius(j, 21) - 1e-6)
    with pytest.raises(InputError, match="needs side both"):
        move_joints(j, PoseMove("hands together", "left"))
    up = move_joints(j, PoseMove("arm up", "left"))
    assert np.all(up[:, 20, 1] > j[:, 15, 1])                                     # left wrist above the head
    down = move_joints(j, PoseMove("arm down", "right"))
    assert np.all(down[:, 21, 1] < j[:, 0, 1] + 0.1)                              # right wrist by the hip
    np.testing.assert_allclose(_elbow_deg(move_joints(j, PoseMove("elbow straight", "left")), "left"), 180.0,
                               atol=0.1)
    before, after = _elbow_deg(j, "right"), _elbow_deg(move_joints(j, PoseMove("elbow bend", "right", 30.0)), "right")
    np.testing.assert_allclose(after, np.maximum(before - 30.0, 10.0), atol=0.1)
    with pytest.raises(InputError, match="unknown"):
        move_joints(j, PoseMove("arm sideways", "left"))
    with pytest.raises(InputError, match=r"\(T, 22, 3\)"):
        move_joints(j[:, :20], PoseMove("arm up", "left"))


def test_leg_and_trunk_moves(walk_motion):
    j = walk_motion.positions.astype(np.float64)
    legs = lambda x: np.linalg.norm(x[:, [4, 7, 5, 8]] - x[:, [1, 4, 2, 5]], axis=-1)  # noqa: E731
    knee = lambda x: parse(x.astype(np.float32)).values[:, :2].numpy()  # noqa: E731
    crouch = move_joints(j, PoseMove("knees bend", "both", 30.0))
    np.testing.assert_allclose(legs(crouch), legs(j), atol=1e-9)
    np.testing.assert_allclose(crouch[:, [7, 8, 10, 11]], j[:, [7, 8, 10, 11]], atol=1e-12)  # feet planted
    assert np.all(crouch[:, 0, 1] < j[:, 0, 1]) and knee(crouch).mean() < knee(j).mean() - 20
    stand = move_joints(crouch, PoseMove("knees straight", "both"))
    assert np.all(stand[:, 0, 1] > crouch[:, 0, 1])
    kick = move_joints(j, PoseMove("knee bend", "left", 30.0))
    np.testing.assert_allclose(knee(kick)[:, 0], np.maximum(knee(j)[:, 0] - 30, 10), atol=0.1)
    np.testing.assert_allclose(legs(kick), legs(j), atol=1e-9)
    from pgr2m.pipeline.leg_moves import stance

    right = stance(j, "right", float(j[:, [7, 8, 10, 11], 1].min())) == 1.0
    np.testing.assert_allclose(kick[right][:, [8, 11]], j[right][:, [8, 11]], atol=1e-3)   # the other foot stays
    assert kick[:, 8, 1].min() >= j[:, 8, 1].min() - 1e-6 and kick[:, 11, 1].min() >= j[:, 11, 1].min() - 1e-6
    up = move_joints(j, PoseMove("foot up", "right"))
    np.testing.assert_allclose(legs(up), legs(j), atol=1e-9)
    assert np.all(up[:, 8, 1] > j[:, 8, 1] + 0.1) and np.array_equal(up[:, 2], j[:, 2])
    wide = move_joints(j, PoseMove("feet apart", "both"))
    feet = lambda x: np.linalg.norm(x[:, 10] - x[:, 11], axis=-1)  # noqa: E731
    assert feet(wide).mean() > feet(j).mean() + 0.1
    lean = move_joints(j, PoseMove("lean forward", "both"))
    spine = lambda x: np.degrees(np.arccos(_unit(x[:, 12] - x[:, 0])[:, 1]))  # noqa: E731
    np.testing.assert_allclose(spine(lean), 25.0, atol=3.0)                           # the walk is upright
    facing = np.cross(_unit((j[:, 16] - j[:, 17]) * [1, 0, 1]), [0.0, 1.0, 0.0])        # left × up
    assert np.all(((lean[:, 12] - j[:, 12]) * facing).sum(-1) > 0.1)                   # forwards, not back
    np.testing.assert_allclose(np.linalg.norm(lean[:, 15] - lean[:, 3], axis=-1),
                               np.linalg.norm(j[:, 15] - j[:, 3], axis=-1), atol=1e-9)  # a rigid turn at spine1
    np.testing.assert_array_equal(lean[:, :6], j[:, :6])       # pelvis, hips, spine1, knees: a rig's pelvis group stays
    np.testing.assert_allclose(spine(move_joints(lean, PoseMove("upright", "both"))), 0.0, atol=1e-6)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_moved_categories_are_those_of_the_moved_joints():
    left = moved_categories([PoseMove("arm up", "left")])
    names = [CATEGORIES[c].name for c in left]
    assert len(left) == 24 and "left elbow" in names and "left upper arm orientation" in names
    assert "right elbow" not in names and "left knee" not in names
    fore = moved_categories([PoseMove("elbow bend", "left", 30.0)])
    assert set(fore) < set(left) and "left elbow vs right elbow height" not in [CATEGORIES[c].name for c in fore]


def test_instruction_edit_and_bad_input(source, model):
    res = edit(source, model, frames=(0, 16), instruction="raise the right arm")
    bins, src = multihot_to_bins(res.pose), multihot_to_bins(source.pose)
    assert torch.all(bins[:4, resolve_category("right hand vs right shoulder height")] == 2)     # above
    assert torch.all(bins[:4, resolve_category("right upper arm orientation")] == 0)             # vertical
    touched = moved_categories([PoseMove("arm up", "right")])
    untouched = [c for c in range(70) if c not in touched]
    assert torch.equal(bins[:, untouched], src[:, untouched]) and torch.equal(bins[4:], src[4:])
    assert res.motion.metadata["edit"]["moves"] == [["arm up", "right", 0.0, 1.0]]
    # without the source joints the move starts from the decoded source codes; an explicit --set still wins
    bare = SourceCodes(source.pose, source.residual, source.text)
    res2 = edit(bare, model, frames=(0, 16), instruction="raise the right arm", changes=["right elbow: 3"])
    assert torch.all(multihot_to_bins(res2.pose)[:4, resolve_category("right elbow")] == 3)
    with pytest.raises(InputError, match="nothing to edit"):
        edit(source, model, frames=(0, 4))
    with pytest.raises(InputError, match="not a span"):
        edit(source, model, frames=(20, 10), changes=["left knee: 1"])
    with pytest.raises(InputError, match="unknown pose category"):
        edit(source, model, changes=["left tentacle: 1"])


def test_every_rule_is_documented():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "editing.md").read_text()
    for rule in RULES:
        assert f"| {rule.name} |" in doc, rule.name


def _heading(j):
    across = (j[:, 1] - j[:, 2]) + (j[:, 16] - j[:, 17])
    return np.degrees(np.unwrap(np.arctan2(-across[:, 2], across[:, 0])))


def test_locomotion_changes_the_path_from_the_span_on(walk_motion, model):
    """"turn left", "walk faster", "stop": the root's path changes from the span on; before it the motion is the
    source exactly, after it the source carried on (turned, or from where the replay got to), the root
    continuous at the seams (no faster than the motion's own peak) and the feet not slid back to the source's
    path (the old rejoin dragged them at metres per second)."""
    src = walk_motion.with_metadata(text="a person walks")
    j0 = src.positions.astype(np.float64)
    peak = np.linalg.norm(np.diff(j0, axis=0), axis=-1).max() * src.fps
    travel = lambda x: np.linalg.norm(np.diff(x[:, 0, [0, 2]], axis=0), axis=-1).sum()  # noqa: E731
    feet = lambda x: np.linalg.norm(np.diff(x[:, [7, 8, 10, 11]][..., [0, 2]], axis=0), axis=-1).max() * src.fps  # noqa: E731
    # a turn to the motion's end: the body faces a quarter turn to its left (+X from +Z) by the last frame
    res = edit(src, model, frames=(30, 60), instruction="turn left", cleanup=False)  # the path's geometry alone
    _outside_follows_the_path(res, src, 30, 60)
    j1 = res.motion.positions.astype(np.float64)
    turned = _heading(j1) - _heading(j0)
    assert abs(turned[-1] - 90.0) < 5.0 and abs(turned[29]) < 1e-6, turned[[29, 45, -1]]
    assert np.abs(j1[45:, 0, [0, 2]] - j0[45:, 0, [0, 2]]).max() > 0.2               # the path left the source's
    assert np.linalg.norm(j1[30, 0] - j1[29, 0]) * src.fps <= peak                     # root continuous at the seam
    assert res.report.effects[0].reached >= 0.8 and res.report.seams_ok
    # a turn, faster, slower and a stop inside a span with source after it: the motion goes on from the span
    for ins, how in (("turn left", "turn"), ("walk faster", "more"), ("walk slower", "less"), ("stop", "none")):
        res = edit(src, model, frames=(10, 40), instruction=ins, cleanup=False)  # a clean-up moves a loop's frames
        _outside_follows_the_path(res, src, 10, 40)
        j1 = res.motion.positions.astype(np.float64)
        held = np.flatnonzero(res.weights >= 1)
        assert held.size >= 4, ins
        if how == "more":
            assert travel(j1[20:34]) > 1.3 * travel(j0[20:34]), ins                 # the eased rate, held
            assert res.report.seam_limit_mps == pytest.approx(1.47 * res.report.source_peak_mps, rel=0.03)
        elif how == "less":
            assert travel(j1[20:34]) < 0.6 * travel(j0[20:34]), ins
        elif how == "none":
            still = j1[18:32]                                                       # between the eased ends
            assert travel(still) < 1e-9 and np.abs(np.diff(still, axis=0)).max() < 1e-9, ins
        for k in (10, 40):                                                  # no jump of the root at either seam
            assert np.linalg.norm(j1[k, 0] - j1[k - 1, 0]) * src.fps <= res.report.seam_limit_mps + 1e-6, (ins, k)
        if how != "turn":             # (a turn swings planted feet about the root; the clean-up plants them)
            assert feet(j1[8:44]) <= feet(j0) * max(1.0, res.report.seam_limit_mps / peak) + 1e-6, ins
        assert res.report.effects[0].reached >= 0.8 and res.report.seams_ok, (ins, res.report.effects[0])


def test_a_turn_is_made_on_the_standing_foot():
    """A turn with the motion's rate turns the body about the foot the source stands on: a foot held still on the
    floor (its middle) stays where it is while the other is in the air, where a turn about the root swings it
    round by the hips' distance. The whole turn is made (the heading a quarter turn by the span's middle, the
    frames before the span the source's), and the report measures it where it is held."""
    from pgr2m.data.procedural import squat
    from pgr2m.pipeline.locomotion import heading_deg, locomotion_quantity

    m = squat(seconds=3.0)
    j = m.positions.astype(np.float64)
    t = np.arange(len(j)) / m.fps
    j[:, [7, 10]] = j[:1, [7, 10]]                              # the left foot still on the floor
    j[:, [8, 11], 1] += 0.2                                     # the right in the air, swinging
    j[:, [8, 11], 0] += 0.1 * np.sin(3 * t)[:, None]
    move = PoseMove("turn", "left", 90.0)
    mid = lambda x: 0.5 * (x[:, 7] + x[:, 10])[:, [0, 2]]        # noqa: E731
    for fps, most in ((m.fps, 1e-9), (None, None)):
        c = locomote(j, 10, 40, move, fps=fps)
        moved = np.linalg.norm(mid(c.joints) - mid(j), axis=-1).max()
        if most is None:
            assert moved > 0.1, moved                           # about the root: the foot swung round
        else:
            assert moved < most, moved
        turned = heading_deg(c.joints) - heading_deg(j)
        assert np.array_equal(c.joints[:10], j[:10]) and abs(turned[25] - 90.0) < 1e-6 and c.turned_deg == 90.0
        assert np.abs(np.diff(turned)).max() < 90.0 / 5, turned  # spread over the span's first half
    what, _, f = locomotion_quantity(move)
    assert f(c.joints[10:40], j[10:40]) == pytest.approx(90.0)   # where the turn is held, not its mean


def test_a_pace_replays_whole_source_frames_after_the_span(walk_motion):
    """The pace's rate is eased in and out and rounded so that the span ends on a source frame; a stop holds a
    source frame; a faster replay past the source's end holds its last frame and says so."""
    j = walk_motion.positions.astype(np.float64)
    for factor in (1.5, 2.0, 1.25, 0.5, 1 / 3, 0.0):
        c = locomote(j, 5, 25, PoseMove("pace", "both", 0.0, factor), ease=6)
        assert c.tail_from == 5 + 20 + round((factor - 1) * 14), factor        # 20 frames, 14 of them held
        assert abs(c.factor - factor) <= 1 / 14 + 1e-12 and (factor != 0 or c.factor == 0.0), factor
        frames = np.minimum(c.tail_from + np.arange(len(j) - 25), len(j) - 1)
        assert np.array_equal(c.joints[25:], j[frames]) and np.array_equal(c.joints[:5], j[:5]), factor
        assert np.array_equal(c.times[25:], frames) and np.array_equal(c.times[:5], np.arange(5)), factor
        np.testing.assert_allclose(c.times[5:25], _replayed_times(c.joints[5:25], j), atol=1e-6)  # what it shows
        rate = np.diff(_replayed_times(c.joints[4:27], j))
        assert rate[0] == pytest.approx(1.0) and rate[-1] == pytest.approx(1.0), (factor, rate)
        assert np.all(np.abs(np.diff(rate)) <= abs(1 - c.factor) / 2 + 1e-6), (factor, rate)   # eased, no jump
    c = locomote(j, 10, 40, PoseMove("pace", "both", 0.0, 2.0), ease=6)
    assert c.held_from is not None and any("holds that frame" in n for n in c.notes)
    c = locomote(j, 10, 40, PoseMove("pace", "both", 0.0, 0.5), ease=6)
    assert c.held_from is None and any("fall past the motion's end" in n for n in c.notes)
    # a span to the motion's end over a longer source (one continued past its end): no seam after it, so no
    # ease back to 1 and no rounding of the rate, and the replay runs on into the extra frames instead of holding
    fast = PoseMove("pace", "both", 0.0, 2.0)
    c = locomote(j, 5, 25, fast, ease=6, frames=25)
    assert c.joints.shape[0] == 25 and c.tail_from is None and c.factor == 2.0 and c.held_from is None
    assert np.array_equal(c.joints[:5], j[:5]) and not c.notes
    short = locomote(j[:25], 5, 25, fast, ease=6)
    assert short.held_from is not None and short.short_by > 0
    np.testing.assert_array_equal(c.joints[:short.held_from], short.joints[:short.held_from])  # the same replay


def _replayed_times(frames, j):
    """The source time each of ``frames`` (n, 22, 3) shows, from the root's travel along the source's (a walk)."""
    root = j[:, 0, 2]                                                # the procedural walk goes straight along +Z
    return np.interp(frames[:, 0, 2], root, np.arange(len(root), dtype=np.float64))


def test_the_decoders_change_made_on_the_source(walk_motion):
    """decoded_on_source: a decoder's change (before → after, in its own canonical frame: turned and moved) is
    made on the source's own bones of the named limbs, in the source's frame; the rest stays the source."""
    from pgr2m.geometry.skeleton import T2M
    from pgr2m.pipeline.edit_decoder import decoded_on_source

    src = walk_motion.positions.astype(np.float64)[10:30]
    c, s = np.cos(1.1), np.sin(1.1)
    turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    canon = src @ turn.T + np.array([0.4, 0.0, -2.0])                 # the decoder's frame differs from the source's
    after = move_joints(canon, PoseMove("arm up", "left"))
    out = decoded_on_source(src, canon, after, np.arange(20.0), {18, 20}, T2M.parents)
    np.testing.assert_allclose(out, move_joints(src, PoseMove("arm up", "left")), atol=1e-6)
    assert decoded_on_source(src, canon[:10], after[:10], np.arange(20.0), {18, 20}, T2M.parents) is None


def test_the_span_takes_the_decoders_edit_where_it_reaches_the_target(walk_motion, model, monkeypatch):
    """The PGR²M decoder's edit is the span's pose when its change reaches the target (here a decoder made to
    raise the arm all the way), the body-side move when it does not (the tiny random model's decoder); the
    report and the edit record say which, frame by frame."""
    import pgr2m.pipeline.edit as editing

    src = walk_motion.with_metadata(text="a person walks")
    res = edit(src, model, frames=(10, 40), instruction="raise the left arm")
    assert res.report.pose_from == "body" and res.report.decoder_pose_reached < 0.8
    assert set(res.report.frame_sources) == {"body", "blend:body"} and len(res.report.frame_sources) == 30
    original = editing.edit_codes

    def reaching(*args, **kw):                   # the decoder's edit raises the left arm in its canonical frame
        out = original(*args, **kw)
        canon = out.codes.joints.astype(np.float64)
        ta, tb = out.tokens
        after = canon.copy()
        after[ta * 4:tb * 4] = move_joints(canon[ta * 4:tb * 4], PoseMove("arm up", "left"))
        return out._replace(before=canon, after=after)

    monkeypatch.setattr(editing, "edit_codes", reaching)
    res = edit(src, model, frames=(10, 40), instruction="raise the left arm")
    _outside_is_the_source(res, src, 10, 40)
    r = res.report
    assert r.pose_from == "decoder" and r.decoder_pose_reached >= 0.8, r.decoder_pose_reached
    assert "decoder" in r.frame_sources and set(r.frame_sources) <= {"decoder", "blend:decoder"}
    assert r.effects[0].reached >= 0.8 and r.effects[0].others_m < 1e-4 and r.seams_ok
    assert res.motion.metadata["edit"]["pose_from"] == "decoder" and "pose from the decoder" in r.summary()


def test_a_motion_continued_by_the_model_keeps_its_own_frames(model):
    """continue_motion: the motion's frames bit for bit, then the model's continuation from where it stands (no
    jump at the junction), the same for the same seed."""
    from pgr2m.pipeline.continuation import continue_motion
    from pgr2m.pipeline.generate import generate

    src = generate("a person walks", model, seconds=2.0, seed=0)[0]
    t = src.num_frames
    ext = continue_motion(src, model, 12, seed=3)
    assert ext.num_frames == t + 12 and np.array_equal(ext.positions[:t], src.positions)
    assert np.isfinite(ext.positions).all() and ext.metadata["continued"]["frames"] == 12
    assert np.array_equal(continue_motion(src, model, 12, seed=3).positions, ext.positions)
    step = np.linalg.norm(np.diff(ext.positions.astype(np.float64), axis=0), axis=-1).max(-1)   # (T + N − 1,)
    assert step[t - 1] <= max(step[: t - 1].max(), step[t:].max()) + 1e-6, step[t - 3:t + 3]
    with pytest.raises(InputError, match="fps"):                              # the model's rate only
        continue_motion(dataclasses.replace(src, fps=30.0), model, 4)


def test_a_faster_pace_past_the_end_of_a_model_made_motion_walks_on(model):
    # the replay needs more source than there is: the model continues it instead of the last frame being held
    from pgr2m.pipeline.generate import generate

    src = generate("a person walks", model, seconds=2.0, seed=0)[0]
    t = src.num_frames
    res = edit(src, model, frames=(10, 30), instruction="walk much faster")
    r = res.report
    assert "continuation" in r.after_span and any("continued the source" in n for n in r.notes), r
    assert not any("holds that frame" in n for n in r.notes)
    out = res.motion.positions
    assert np.array_equal(out[:10], src.positions[:10]) and out.shape == src.positions.shape
    assert np.abs(np.diff(out[30:t], axis=0)).max() > 1e-4                    # it moves on: no frame held


def _rising(motion):
    """``motion`` lifted steadily by 40 cm over its frames: its end is like none of its earlier frames."""
    up = motion.positions.copy()
    up[..., 1] += np.linspace(0.0, 0.4, motion.num_frames, dtype=np.float32)[:, None]
    return dataclasses.replace(motion, positions=up)


def test_a_motion_goes_on_from_its_own_frames(walk_motion):
    """loop_motion (a source the model did not make): its frames bit for bit, then its own frames again from the
    one most like its last — the same poses turned and moved on, pass after pass, bones as they were, the walk's
    pace kept and no joint at a junction faster than the motion's peak."""
    from pgr2m.cleanup import CleanupConfig
    from pgr2m.pipeline.continuation import find_loop, loop_motion

    src, t = walk_motion, walk_motion.num_frames
    loop = find_loop(src.positions, src.fps)
    n = 2 * loop.period + 7                                                    # three passes
    ext = loop_motion(src, n)
    x, s = ext.positions.astype(np.float64), src.positions.astype(np.float64)
    assert ext.num_frames == t + n and np.array_equal(ext.positions[:t], src.positions)
    assert ext.metadata["continued"] == {"frames": n, "loop_from": loop.start, "loop_pose_m": round(loop.pose_m, 4),
                                         "loop_speed_m_s": round(loop.speed_m_s, 3), "join_s": JOIN_SECONDS}
    again = s[loop.start + 1 + np.arange(n) % loop.period]
    settled = np.ones(n, dtype=bool)
    for j in range(0, n, loop.period):                                         # each junction's fade
        settled[j:j + int(np.ceil(JOIN_SECONDS * src.fps)) + 1] = False
    np.testing.assert_allclose(_facing_poses(x[t:])[settled], _facing_poses(again)[settled], atol=1e-4)
    bones = lambda m: np.linalg.norm(m - m[:, np.maximum(src.parents, 0)], axis=-1)   # noqa: E731
    np.testing.assert_allclose(bones(x[t:]), np.broadcast_to(bones(s[:1]), (n, 22)), atol=1e-5)
    speed = lambda m: np.linalg.norm(np.diff(m[:, 0, [0, 2]], axis=0), axis=-1).mean() * src.fps  # noqa: E731
    assert abs(speed(x[t - 1:]) - speed(s[loop.start:])) < 0.05 * speed(s[loop.start:])
    step = np.linalg.norm(np.diff(x, axis=0), axis=-1).max(-1)
    assert step[t - 1:].max() <= step[:t - 1].max() + 1e-6
    assert np.array_equal(loop_motion(src, n).positions, ext.positions)        # deterministic
    cleaned = loop_motion(src, n, cleanup=CleanupConfig(measure=False))
    assert np.array_equal(cleaned.positions[:t], src.positions) and np.isfinite(cleaned.positions).all()


def test_a_motion_unlike_its_own_end_is_not_looped(walk_motion):
    from pgr2m.pipeline.continuation import loop_motion

    with pytest.raises(InputError, match="like none of its earlier frames"):
        loop_motion(_rising(walk_motion), 20)
    with pytest.raises(InputError, match="too short"):
        loop_motion(dataclasses.replace(walk_motion, positions=walk_motion.positions[:8]), 20)
    assert loop_motion(walk_motion, 0) is walk_motion


def test_a_faster_pace_past_the_end_of_any_other_motion_goes_on_from_its_own_frames(walk_motion, model):
    src = walk_motion                                             # the procedural walk: not the model's
    res = edit(src, model, frames=(10, 34), instruction="walk much faster", cleanup=False)  # its own frames, as they are
    r = res.report
    assert "from its own frames" in " ".join(r.notes) and not any("holds that frame" in n for n in r.notes), r
    assert re.search(r"frames of its own frames from \d+ on, again", r.after_span), r.after_span
    _outside_follows_the_path(res, src, 10, 34)
    # which source frame each frame shows: the whole frames after the span the source's own, and past its end the
    # frames after the loop's (the walk's steps again, each pose about the root the source's)
    st = res.source_time
    k = int(re.search(r"its own frames from (\d+) on", r.after_span).group(1)) - 1
    assert st is not None and res.motion.metadata["edit"]["source_time"] == [round(float(x), 4) for x in st]
    assert np.array_equal(st[:10], np.arange(10)) and np.all(np.diff(st[10:34]) > 0)
    t = src.num_frames
    looped = np.flatnonzero(np.diff(st) < 0)             # the last frame before each junction
    assert looped.size and st[looped[0] + 1] == k + 1, (k, st[looped[0] - 2:looped[0] + 3])
    for i in range(34, looped[0] + 1):                   # the source's frames after the span, exactly
        assert st[i] == int(st[i]) and np.array_equal(res.motion.positions[i], src.positions[int(st[i])]), i
    assert st[looped[0]] == t - 1 and k <= st[-1] < t - 1
    assert np.array_equal(np.diff(st[looped[0] + 1:]), np.ones(t - looped[0] - 2))

    def shape(p):                                        # (22, 22) joint distances: the pose whichever way it faces
        return np.linalg.norm(p[:, None] - p[None], axis=-1)

    late = looped[0] + 1 + int(np.ceil(0.8 * src.fps))  # after the junction's fade (0.4 s, twice where too fast)
    for i in range(late, t):
        d = np.abs(shape(res.motion.positions[i].astype(np.float64)) - shape(src.positions[int(st[i])]))
        assert d.max() < 0.02, (i, st[i], d.max())
    root = res.motion.positions[:, 0, [0, 2]].astype(np.float64)
    assert (np.linalg.norm(np.diff(root[34:], axis=0), axis=-1) > 0.01).all()  # it walks on to the end
    # a motion whose end is like none of its frames holds the last frame, and says so
    held = edit(_rising(src), model, frames=(10, 34), instruction="walk much faster")
    assert any("holds that frame" in n for n in held.report.notes), held.report.notes
    assert any("could not go on from its own frames: the motion's end is like none" in n for n in held.report.notes)
    assert "its last frame held" in held.report.after_span


@pytest.mark.parametrize("hold", [True, False])
def test_a_loop_keeps_the_foot_it_stands_on_at_its_junction(walk_motion, hold, monkeypatch):
    """Over the junction's fade the body is moved so that a foot the source stands on there does not slide (with
    the hold off, monkeypatched, the procedural walk's standing foot slides: the test can fail)."""
    from pgr2m.geometry.skeleton import T2M
    from pgr2m.pipeline import continuation

    if not hold:
        monkeypatch.setattr(continuation, "LOOP_STILL_FOOT_M_S", 0.0)
    src = dataclasses.replace(walk_motion, positions=walk_motion.positions[:52])   # ends mid-stance, off-cycle
    ext = continuation.loop_motion(src, 30)
    t, fps, k = src.num_frames, src.fps, ext.metadata["continued"]["loop_from"]
    s, x = src.positions.astype(np.float64), ext.positions.astype(np.float64)
    feet = (list(T2M.contact_order[:2]), list(T2M.contact_order[2:]))
    slide = 0.0
    for i in range(1, int(np.ceil(continuation.JOIN_SECONDS * fps)) + 1):
        f = k + i
        for leg in feet:
            own = np.linalg.norm((s[f, leg] - s[f - 1, leg])[:, [0, 2]], axis=-1).max() * fps
            if own < continuation.LOOP_STILL_FOOT_M_S or not hold and own < 0.3:
                made = np.linalg.norm((x[t - 1 + i, leg] - x[t - 2 + i, leg])[:, [0, 2]], axis=-1).max() * fps
                slide = max(slide, made - own)
    assert (slide < 0.02) == hold, slide


def test_a_knee_set_by_its_label_keeps_a_standing_foot_on_the_floor(wave_motion, walk_motion):
    """``--set "right knee: bent 110-120 deg"`` turned the shin alone: a standing foot rose 23 cm off the floor and
    stayed there for the whole span (an audit, four Bandai Namco takes). A knee's label is set as "bend the knee"
    is: standing on both feet the heel lifts about the toe; on one, the body sinks over it."""
    from pgr2m.pipeline.label_moves import label_goal, solve_labels
    from pgr2m.pipeline.limbs import knee_deg

    j = wave_motion.positions.astype(np.float64)                                    # standing on both feet
    out = solve_labels(j, [label_goal(1, 12)], np.eye(3), fps=wave_motion.fps)     # right knee: 120-130°
    assert (knee_deg(j, "right") - knee_deg(out, "right")).mean() > 10.0
    np.testing.assert_allclose(out[:, 11], j[:, 11], atol=2e-3)                      # the right toe stays
    assert out[:, [8, 11], 1].min() >= j[:, [8, 11], 1].min() - 1e-3                 # not under the floor
    w = move_joints(walk_motion.positions.astype(np.float64), PoseMove("knees bend", "both", 20.0))
    out = solve_labels(w, [label_goal(1, 12)], np.eye(3), fps=walk_motion.fps)      # a walk: nearer the bin
    off = lambda x: np.abs(knee_deg(x, "right") - np.clip(knee_deg(x, "right"), 120.0, 130.0)).mean()  # noqa: E731
    assert off(out) < 0.5 * off(w)
    assert out[:, [8, 11], 1].min() >= w[:, [8, 11], 1].min() - 1e-3


def test_feet_placed_on_a_motion_that_never_steps_say_why_they_did_not_move(wave_motion, model):
    """"feet apart" over a standing take reached 0–1 % and the note said only that (an audit): a standing foot
    moves at its next step, and the take takes none. The note now says so."""
    res = edit(wave_motion, model, frames=(5, 35), instruction="feet apart")
    said = [n for n in res.report.notes if "reached only" in n]
    assert said and "stand through the whole span" in said[0] and "next step" in said[0], res.report.notes
    assert res.report.effects[0].reached < 0.1
    # the feet wait, and so does the body: the target's pelvis sank for feet that never moved (a goodbye's 3 cm)
    np.testing.assert_allclose(res.motion.positions, wave_motion.positions, atol=1e-3)   # (a straight knee: 0.6 mm)


def test_feet_apart_sinks_the_body_so_straight_standing_legs_reach_the_floor(wave_motion):
    """A straight standing leg did not reach its foot's new place: the foot hung 1.9–2.8 cm in the air through a
    Bandai Namco goodbye's whole "feet apart" span (an audit). The body sinks instead, smoothly."""
    j = wave_motion.positions.astype(np.float64)
    for kind in ("feet apart", "feet together"):
        out = move_joints(j, PoseMove(kind, "both", 1.0), fps=wave_motion.fps)
        np.testing.assert_allclose(out[:, [7, 8, 10, 11], 1], j[:, [7, 8, 10, 11], 1], atol=1e-3)   # on the floor
        gap = lambda x: np.abs(x[:, 7, 0] - x[:, 8, 0]).mean()  # noqa: E731
        assert (gap(out) > gap(j) + 0.2) if kind == "feet apart" else (gap(out) < gap(j))
        for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)):                                  # bones kept
            np.testing.assert_allclose(np.linalg.norm(out[:, a] - out[:, b], axis=-1),
                                       np.linalg.norm(j[:, a] - j[:, b], axis=-1), atol=1e-6)
    sink = j[:, 0, 1] - move_joints(j, PoseMove("feet apart", "both", 1.0), fps=wave_motion.fps)[:, 0, 1]
    assert sink.min() > 0.005 and np.abs(np.diff(sink, 2)).max() * wave_motion.fps ** 2 < 1.0     # no bobbing


def test_a_joint_that_snaps_inside_the_span_is_said():
    # a straightened swinging knee snapped 134 → 175 → 144° inside the held frames (10.7 m/s ankle) and the
    # report said nothing: the seams are checked at the blends only (an audit)
    from pgr2m.pipeline.edit_checks import pop as _pop

    t = np.linspace(0, 2, 41)[:, None, None]
    still = np.concatenate([np.sin(t) * [[0.1, 0.0, 0.0]], np.zeros((41, 1, 3))], axis=1)     # 0.1 m/s at most
    assert _pop(still, 10, 30, 20.0, 0.1, ("a", "b")) is None
    snap = still.copy()
    snap[20, 1] += [0.0, 0.2, 0.0]                                                          # 4 m/s for a frame
    said = _pop(snap, 10, 30, 20.0, 0.1, ("a", "b"))
    assert said is not None and said.startswith("inside the span the b moves at 4.0 m/s between frames 19 and 20")
    assert _pop(snap, 25, 35, 20.0, 0.1, ("a", "b")) is None                               # outside this span


def test_a_half_turn_is_measured_as_one(walk_motion):
    # "turn right a lot" (180°) made was reported "→ -20.1 deg (target -160), reached 13 %": headings wrap at ±180°
    from pgr2m.pipeline.locomotion import locomotion_quantity

    j = walk_motion.positions.astype(np.float64)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        turned = turn_y(j - j[:1, :1] * [1, 0, 1], np.full(len(j), np.radians(180.0 + sign * 0.5)))
        f = locomotion_quantity(PoseMove("turn", side, 180.0))[2]
        assert f(j, j) == 0.0 and abs(f(turned, j) - sign * 180.0) < 1.0, (side, f(turned, j))
        quarter = turn_y(j - j[:1, :1] * [1, 0, 1], np.full(len(j), sign * np.radians(90.0)))
        assert abs(locomotion_quantity(PoseMove("turn", side, 90.0))[2](quarter, j) - sign * 90.0) < 1e-6


def test_both_feet_off_the_floor_where_the_source_stands_is_said(walk_motion):
    # "lift the left foot" on a walking take held the foot up while the other leg stepped on: the body in the air
    # for 20 of 90 frames, reported as "reached 100 %" (an audit)
    from pgr2m.pipeline.edit_checks import afloat as _afloat

    j = walk_motion.positions.astype(np.float64)
    assert _afloat(j, j, 0, len(j)) is None
    up = j.copy()
    up[10:20, :, 1] += 0.2                                          # the whole body 20 cm up for ten frames
    said = _afloat(up, j, 0, len(j))
    assert said is not None and said.startswith("both feet are off the floor in 10 frames of the span (10–19)")
    assert _afloat(up, j, 25, len(j)) is None


def test_a_stop_held_with_a_foot_up_is_said(wave_motion):
    # "stop" on a run held the runner mid-stride, a foot 34 cm up, and said nothing (an audit)
    from pgr2m.pipeline.edit_checks import last_held as _last_held
    from pgr2m.pipeline.edit_checks import stop_in_the_air as _stop_in_the_air

    j = wave_motion.positions.astype(np.float64)                            # standing on both feet
    w = np.zeros(len(j))
    w[10:30] = 1.0
    w[30:34] = [0.8, 0.6, 0.4, 0.2]
    assert _last_held(w, 5, 34) == 29
    low = int(np.argmin(j[:, [7, 8, 10, 11], 1].max(-1)))                  # both feet lowest
    assert _stop_in_the_air(j, j, low) is None
    up = j.copy()
    up[low, [8, 11], 1] += 0.3
    said = _stop_in_the_air(up, j, low)
    assert said is not None and said.startswith("the stop holds a pose with the right foot")


def test_slightly_raises_an_arm_part_of_the_way(walk_motion):
    # "raise the left arm slightly" went fully overhead, as the plain instruction does (an audit)
    from pgr2m.pipeline.edit_effects import move_quantity

    j = walk_motion.positions.astype(np.float64)
    (move,), (half,) = parse_instruction("raise the left arm").moves, parse_instruction("raise the left arm slightly").moves
    assert half.factor == 0.5 and move.factor == 1
    f = move_quantity(move)[2]
    before, full, part = f(j), f(move_joints(j, move)), f(move_joints(j, half))
    np.testing.assert_allclose(part, (before + full) / 2, atol=2.0)          # about half the angle, each frame
    for a, b in ((16, 18), (18, 20)):                                         # the arm's bones keep their lengths
        np.testing.assert_allclose(np.linalg.norm(move_joints(j, half)[:, a] - move_joints(j, half)[:, b], axis=-1),
                                   np.linalg.norm(j[:, a] - j[:, b], axis=-1), atol=1e-9)
