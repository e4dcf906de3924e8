"""Editing a motion over a span of frames (paper Sec. III-H, IV-E): only what the animator selected changes.

``edit(motion, model, frames=(a, b), instruction="raise the left arm")`` or ``changes=["left elbow: straight"]``:

1. **outside** [a, b) the result *is* the source: the same array values, frames, frame rate and world
   placement (root included), never re-encoded or re-decoded — except that after a locomotion move's span
   the source carries on from where the span left it (:mod:`pgr2m.pipeline.edit_carry`: the source's own
   poses, turned and moved rigidly or re-timed; the report's ``after_span``), so the feet are not dragged
   back to the source's path;
2. the asked change is made **on the body**, on the source's own joints over the span: an instruction's pose
   moves (:mod:`pgr2m.pipeline.pose_moves`, e.g. the wrists pulled towards the spine by IK), then the
   ``--set`` labels (:mod:`pgr2m.pipeline.label_moves`: the category's limb turned until its measured value
   lies in the asked bin; set last, so they win). Joints no change names keep the source's pose relative to
   the root, and the root's path is the source's (a crouch lowers the pelvis) unless the instruction is about
   locomotion (:mod:`pgr2m.pipeline.locomotion`: "turn left", "walk faster", "stop"), made first;
3. that target (or step 4's) is blended into the source over ``blend`` frames inside the span at each seam
   (:mod:`pgr2m.pipeline.edit_span`; by default 0.3 s, lengthened until the seams are no faster than the
   motion's own peak joint speed);
4. PGR²M's own edit is made on the codes (:mod:`pgr2m.pipeline.edit_codes`): the source tokenized (at the
   model's frame rate; a resampling is said), its pose codes changed inside the span's pose-code frames to
   those of the target, residual codes re-predicted there by the Refine Transformer (``residual="refine"``;
   ``"keep"`` / ``"drop"``), and decoded;
   the decoder's change (each bone's turn from the decoded source codes to the decoded edited codes) is made
   on the source's own bones of the named limbs (:mod:`pgr2m.pipeline.edit_decoder`), and that pose is the
   span's (``pose_from="decoder"``) when it reaches every asked change's target at least :data:`REACH_GOAL`
   of the way where held; otherwise the body-side target of step 2 is (``pose_from="body"``). The report says
   which, per span frame (``frame_sources``), and how far the decoder went.

The report (:class:`EditReport`) gives the largest change outside the span (0 by construction, measured), the
seam speeds and each asked change's effect (:mod:`pgr2m.pipeline.edit_effects`).

Shapes: T frames, n = b − a span frames, T′ pose-code frames, S stages, J = 22 joints, P = 392 codes.
"""

from __future__ import annotations

import logging
import numbers
import os
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.geometry.realise import realise
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion
from pgr2m.pipeline.edit_carry import carry_on
from pgr2m.pipeline.edit_checks import afloat, last_held, pop, stop_in_the_air
from pgr2m.pipeline.edit_codes import SourceCodes, edit_codes, tokenize_motion
from pgr2m.pipeline.edit_decoder import decoded_on_source, model_times
from pgr2m.pipeline.edit_effects import (
    NOTHING_ASKED,
    label_effect,
    move_quantity,
    named_joints,
    reached_share,
    span_effects,
)
from pgr2m.pipeline.edit_feet import FOOT_PLACING, feet_stay, held_frames
from pgr2m.pipeline.edit_report import EditReport
from pgr2m.pipeline.edit_seams import clean_span
from pgr2m.pipeline.edit_span import choose_blend
from pgr2m.pipeline.generate import decode_codes, vocabulary_matches
from pgr2m.pipeline.instructions import RULES, Change, Instruction, Rule, parse_instruction
from pgr2m.pipeline.label_moves import LabelGoal, label_drivers, label_goal, solve_labels
from pgr2m.pipeline.locomotion import is_locomotion
from pgr2m.pipeline.pose_moves import move_joints
from pgr2m.pipeline.text_to_motion import BACKENDS, TextToMotionModel, check_precision
from pgr2m.pipeline.threads import ThreadPlan
from pgr2m.posecodes import CATEGORIES, parse
from pgr2m.posecodes.editing import parse_edit_spec, resolve_category

__all__ = ["Change", "Rule", "RULES", "Instruction", "parse_instruction", "SourceCodes", "EditReport", "EditResult",
           "edit", "on_rig", "tokenize_motion", "RESIDUAL_MODES", "REACH_GOAL"]

RESIDUAL_MODES = ("refine", "keep", "drop")
#: an asked change that gets less of the way than this is reported as short (docs/editing.md)
REACH_GOAL = 0.8
#: a span whose feet are all within this of the source's is not cleaned up (an arm raised: the legs stay the take's)
FEET_KEPT_M = 1e-4

log = logging.getLogger(__name__)


class EditResult(NamedTuple):
    """An edit's outcome: the edited motion, the source, diagnostic decodings, the codes and the report."""

    motion: Motion            # the edited motion: the source outside the span
    before: Motion            # the source as given (the "before" of a comparison)
    reconstruction: Motion | None  # PGR²M's decoding of the source codes (canonical, model fps), a diagnostic
    decoded: Motion | None    # PGR²M's decoding of the edited codes (canonical, model fps), a diagnostic
    source: SourceCodes | None
    pose: torch.Tensor | None      # edited pose codes (T′, 392) bool
    residual: torch.Tensor | None  # edited residual codes (S, T′), None for residual="drop"
    report: EditReport
    weights: np.ndarray       # (T,) how much of the edit each frame holds: 0 outside the span, 1 where held
    # (T,) the source frame each frame shows, fractional between two and NaN where none does (a pace re-times
    # the motion: "walk faster" replays the source faster, then goes on from the frame it reached); None: each
    # frame its own
    source_time: np.ndarray | None = None


# --------------------------------------------------------------------------------------- editing

def _changes(changes: Sequence[str | Change | tuple[int, int]]) -> list[Change]:
    out = []
    for c in changes:
        if isinstance(c, Change):
            out.append(c)
        elif isinstance(c, str):
            out.append(Change(*parse_edit_spec(c), 0))
        else:
            cat, b = c
            out.append(Change(resolve_category(cat), int(b), 0))
    return out


def _heading(joints0: np.ndarray) -> np.ndarray:
    """(3, 3) the turn about Y that makes frame ``joints0`` (22, 3) face +Z with its left at +X."""
    across = (joints0[1] - joints0[2]) + (joints0[16] - joints0[17])           # right → left, hips + shoulders
    x, z = float(across[0]), float(across[2])
    n = np.hypot(x, z)
    if n < 1e-9:
        return np.eye(3)
    c, s = x / n, z / n                                                      # left → +X: turn by −atan2(z, x)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _goals(changes: Sequence[Change], joints: np.ndarray, heading: np.ndarray) -> list[LabelGoal]:
    """Resolve changes to one bin per category (a shift moves the span's most common bin), body convention."""
    goals = []
    bins = None
    for c in changes:
        n = CATEGORIES[c.category].num_bins
        if c.bin is None:
            if bins is None:
                bins = parse((joints @ heading.T).astype(np.float32)).bins.numpy()
            b = int(np.clip(np.bincount(bins[:, c.category]).argmax() + c.shift, 0, n - 1))
        else:
            b = int(c.bin)
        goals = [g for g in goals if g.category != c.category] + [label_goal(c.category, b)]
    return goals


def on_rig(motion: Motion) -> Motion:
    """Return a motion retargeted to the T2M joints by joint names put on a rig, so exports reproduce it.

    Joints picked and interpolated by name are not quite a rig's (:func:`~pgr2m.geometry.realise.realise`)."""
    return replace(motion, positions=realise(motion.positions, motion.parents, motion.joint_names, motion.fps))


def _source_motion(source: Motion | SourceCodes, model: TextToMotionModel) -> tuple[Motion, list[int] | None]:
    """Put the source on the T2M joints in T2M order; also return the given motion's order (None: the same)."""
    if isinstance(source, Motion):
        names = tuple(source.joint_names)
        if names == T2M.joint_names:
            return source, None
        if sorted(names) == sorted(T2M.joint_names):             # a BVH lists its joints depth-first
            perm = [names.index(n) for n in T2M.joint_names]
            return replace(source, joint_names=T2M.joint_names, parents=T2M.parents,
                           positions=source.positions[:, perm], rotations=None), perm
        from pgr2m.data.motion_io import to_t2m

        try:                                                     # another rig: retargeted by joint names
            moved = to_t2m(source, str(source.metadata.get("source", "motion")))
        except InputError as exc:
            raise InputError(f"editing needs the 22-joint T2M skeleton; the motion has {source.num_joints} joints "
                             f"({', '.join(names[:4])}, …) and {exc}; retarget it first "
                             "(`pgr2m edit MOTION --profile NAME`)") from None
        log.warning("edit: the %d-joint motion was retargeted to the T2M joints by joint names; the edited "
                    "motion is that retargeted motion", source.num_joints)
        return on_rig(moved), None
    joints = source.joints if source.joints is not None else decode_codes(model, source.pose, source.residual)
    return Motion.from_joints(joints, fps=model.fps, text=source.text), None


#: notes that say how an edit was made as asked (the report and the CLI's summary carry them): logged at info
_SAID_AT_INFO = ("the model's codes were made from the source resampled", "the span was not cleaned up",
                 "the replay needed", "the span's clean-up faded in over")


def _span(frames) -> tuple[int, int]:
    """Return ``frames`` as (start, stop): a pair of whole numbers or the CLI's "START:STOP" text."""
    if isinstance(frames, str):
        parts = frames.split(":")
        if len(parts) == 2 and all(p.strip().lstrip("-").isdigit() for p in parts):
            return int(parts[0]), int(parts[1])
    elif (isinstance(frames, (tuple, list)) and len(frames) == 2
          and all(isinstance(f, numbers.Integral) and not isinstance(f, bool) for f in frames)):
        return int(frames[0]), int(frames[1])
    raise InputError(f"frames {frames!r:.40}: expected (start, stop) whole numbers or 'START:STOP', half-open")


def _least_reach(span: np.ndarray, held: np.ndarray, cand: np.ndarray, body, moved, goals, heading,
                 named) -> float | None:
    """Return the least share of its target any asked change reaches on ``cand`` (n, 22, 3), the ``held`` frames.

    ``span`` holds the source's frames of the span (``held`` indexes them); each pose move's target is that move
    made on the body over the span (``moved``: the span after each of ``body``), at the held frames (None:
    nothing asked — also where every move asks next to nothing of its quantity, :data:`NOTHING_ASKED`: "feet
    together" of feet already together took the decoder's change, which had "reached" it and slid the standing
    feet at 0.22 m/s)."""
    reach = []
    asked = bool(goals)
    for m, nxt in zip(body, moved, strict=True):
        _, unit, f = move_quantity(m)
        want = f(nxt[held]).mean() - f(span[held]).mean()
        asked |= abs(want) >= NOTHING_ASKED.get(unit, 1e-6)
        reach.append(float(reached_share(want, f(cand).mean() - f(span[held]).mean(), unit)))
    if not asked:
        return None
    span = span[held]
    for g in goals:
        reach.append(label_effect(g, span, cand, heading, named).reached)
    return min(reach) if reach else None


def _decoder_pose(span, body, goals, loco, dec_before, dec_after, a: int, b: int, fps: float, model_fps: float,
                  parents, heading, named) -> np.ndarray | None:
    """Make the decoder's change on the source's named limbs over the span.

    See :func:`~pgr2m.pipeline.edit_decoder.decoded_on_source`; None when there is no decoding of the span
    or the edit is about locomotion (the decoder's root path is not the source's: the body-side path is
    kept)."""
    if dec_before is None or loco:
        return None
    return decoded_on_source(span, dec_before, dec_after, model_times(a, b, fps, model_fps), named, parents)


def edit(source: Motion | SourceCodes, model: TextToMotionModel | str | os.PathLike | None = "default", *,
         frames: tuple[int, int] | None = None, changes: Sequence[str | Change | tuple[int, int]] = (),
         instruction: str | None = None, text: str | None = None, residual: str = "refine", seed: int = 0,
         greedy: bool = True, blend: int | None = None, threads: int | ThreadPlan | None = None,
         cleanup: bool = True, precision: str | None = None, strict_vocabulary: bool = False) -> EditResult:
    """Edit ``source`` over ``frames`` = (start, stop), its own frames, half-open (None = the whole motion).

    ``model``: a loaded model, a path, or ``"default"`` (the built-in model). ``blend``: transition frames at
    each seam (None: automatic, module docstring). ``text``: the caption for the Refine Transformer (default:
    the motion's own). Instruction moves are made first, ``changes`` (labels) last. ``threads``: a count for
    every model stage, or a :class:`~pgr2m.pipeline.threads.ThreadPlan`. ``cleanup`` (on by default, as
    in :func:`~pgr2m.pipeline.generate.generate`): run the motion clean-up (:func:`pgr2m.cleanup.cleanup_motion`)
    on the span only, every other frame kept bit-identical; False: the span as the model decoded it.
    ``precision``: of the base and refine Transformers, ``"fp32"`` or ``"int8"`` (None: the model's own;
    :meth:`~pgr2m.pipeline.generate.TextToMotionModel.with_precision`), recorded in the metadata.
    ``strict_vocabulary``: refuse a ``text`` the model does not know or was measured to do poorly, before
    editing (:func:`~pgr2m.pipeline.generate.vocabulary_matches`)."""
    if precision is not None:
        check_precision(precision)
    if not isinstance(model, TextToMotionModel):
        model = TextToMotionModel.load(model)
    model = model.with_precision(precision)
    if residual not in RESIDUAL_MODES:
        raise InputError(f"residual mode {residual!r} is unknown; expected one of {list(RESIDUAL_MODES)}")
    given = source
    src, perm = _source_motion(source, model)
    codes = source if isinstance(source, SourceCodes) else None
    asked = parse_instruction(instruction) if instruction else Instruction([], [])
    unread = [f"the instruction's words {asked.ignored!r} match no rule and were not made (docs/editing.md lists "
              "what is understood)"] if asked.ignored else []
    todo = _changes(changes) + asked.changes
    if not todo and not asked.moves:
        raise InputError("nothing to edit: give at least one change ('left elbow: straight') or an instruction")
    t, fps = src.num_frames, src.fps
    a, b = (0, t) if frames is None else _span(frames)
    if not 0 <= a < b <= t:
        raise InputError(f"frames {a}:{b} are not a span inside the motion's {t} frames "
                         f"(expected 0 <= start < stop <= {t}, half-open)")
    # a new caption: is it known? (refused here, before any work, under strict_vocabulary)
    known = vocabulary_matches(model, [text], strict=strict_vocabulary) if text is not None else None
    caption = text if text is not None else str(src.metadata.get("text", ""))
    notes: list[str] = list(unread)
    if not caption:
        notes.append("the motion has no caption: the Refine Transformer was given an empty text (use --text)")

    # the change on the body: moves first, then labels (in the codes' measuring frame)
    heading = _heading(src.positions[0].astype(np.float64))
    span = src.positions[a:b].astype(np.float64)
    loco = [m for m in asked.moves if is_locomotion(m)]          # the path and pace first, then the body
    body = [m for m in asked.moves if not is_locomotion(m)]
    carry = carry_on(src, a, b, loco, model, perm, seed, cleanup)  # the path and pace first, then the body
    full, shown, notes = carry.joints, carry.shown, notes + carry.notes
    # what the frames outside the span are: the source, or after a locomotion move the source carried on
    reference = src.positions if not loco else full.astype(src.positions.dtype)
    target = full[a:b]
    moved: list[np.ndarray] = []                      # the span after each pose move, in order (made once:
    for m in body:                                    # the report and the decoder's test read them too)
        target = move_joints(target, m, fps)
        moved.append(target)
    goals = _goals(todo, target, heading)
    target = solve_labels(target, goals, heading, fps=fps)

    # PGR²M's own edit of the codes; its decoded change is the span's pose where it reaches every target
    codes, pose, res, dec_before, dec_after, (ta, tb), counts, more = edit_codes(
        src, codes, model, asked.moves, goals, a, b, caption, residual, seed, greedy, threads)
    notes += more
    named = named_joints(asked.moves, label_drivers([g.category for g in goals]))
    cand = _decoder_pose(span, body, goals, loco, dec_before, dec_after, a, b, fps, model.fps, src.parents,
                         heading, named)
    pace = max([1.0, *carry.paces])
    hold_feet = any(m.kind in FOOT_PLACING for m in asked.moves)      # a standing foot waits for its step
    pose_from, dec_reach = "body", None
    if cand is not None:               # the decoder's change, where it reaches every target over the held frames
        k, weights, out, speeds, legs = choose_blend(src.positions, cand, a, b, fps, src.parents, blend, pace,
                                                     base=reference, hold_feet=hold_feet)
        h = held_frames(weights, legs, fps)
        dec_reach = _least_reach(span, h - a, out[h].astype(np.float64), body, moved, goals, heading, named)
        if dec_reach is not None and dec_reach >= REACH_GOAL and (
                feet_stay(src.positions, out, a, b, fps)):   # standing feet stay where the source has them
            pose_from = "decoder"
    if pose_from == "body":
        k, weights, out, speeds, legs = choose_blend(src.positions, target, a, b, fps, src.parents, blend, pace,
                                                     base=reference, hold_feet=hold_feet)
    outside = np.ones(t, dtype=bool)                  # the frames the edit keeps as they are (the reference's)
    outside[a:b] = False
    feet = list(T2M.contact_order)
    if cleanup and np.abs(out[a:b, feet] - src.positions[a:b, feet]).max() <= FEET_KEPT_M:
        cleanup = False                               # nothing to plant: the span's feet are the source's
        notes.append("the span was not cleaned up: the edit left every foot where the source has it")
    if cleanup:                                       # feet, floor and jitter, on the span alone
        made = str(src.metadata.get("backend", "")) in BACKENDS
        out, speeds, said = clean_span(src, out, outside, weights, a, b, pace, speeds, generated=made)
        notes += said
    else:                  # the blend of two poses bends a rig's joint groups (hips and spine, neck and collars)
        out = realise(out, src.parents, src.joint_names, fps, rest_frames=outside if outside.sum() >= 2 else None)
        out[outside] = reference[outside]
    stop = any(m.kind == "pace" and float(m.factor) == 0.0 for m in asked.moves)
    for said in (pop(out, a, b, fps, speeds.limit, src.joint_names), afloat(out, reference, a, b),
                 stop_in_the_air(out, src.positions, last_held(weights, a, b)) if stop else None):
        if said:
            notes.append(said)
    if blend is not None and k < blend:               # --blend asked more than the span holds
        sides = "the span" if (a == 0) != (b == t) else "half the span (a seam at each end)"
        notes.append(f"blend {blend} was shortened to {k} frames: a transition fits in {sides}, {b - a} frames")
    if not speeds.ok:
        notes.append(f"a seam is faster ({speeds.worst:.2f} m/s) than the motion's own peak ({speeds.limit:.2f}); "
                     "widen the span or give a longer --blend")

    frame_sources = tuple(pose_from if w >= 1.0 else f"blend:{pose_from}" for w in weights[a:b])

    # effects, where the edit is held (or at its fullest)
    held = held_frames(weights, legs, fps)
    dec_span = None                    # PGR²M's decodings over the same (held) time, at the model's rate
    if dec_before is not None:
        r = model.fps / fps
        lo, hi = int(held.min() * r), min(int(np.ceil((held.max() + 1) * r)), dec_after.shape[0])
        if hi > lo:
            dec_span = (dec_before[lo:hi].astype(np.float64), dec_after[lo:hi].astype(np.float64))
    effects, dec = span_effects(span, out, held, a, loco, carry.targets, body, moved, goals, heading, named,
                                dec_span)
    waited = hold_feet and float(np.abs(legs[a:b]).max(initial=0.0)) < 0.05     # no foot ever left its place
    peak = float(weights[a:b].max(initial=0.0))                     # a span all blend never holds the edit
    for e in effects:
        if e.reached < REACH_GOAL:
            why = ("; the feet stand through the whole span, and a standing foot moves only at its next step, "
                   "which the source does not take there (widen the span to a step)") if waited else (
                f"; the span ({b - a} frames) is all transition (a {k}-frame blend at each seam) and goes only "
                f"{100 * peak:.0f} % of the way at its fullest (widen the span, or give a shorter --blend)"
                if peak < 1.0 else "")
            notes.append(f"{e.change} reached only {100 * e.reached:.0f} % of its target{why}")
    max_out = float(np.abs(out[outside] - reference[outside]).max()) if outside.any() else 0.0
    base = given if isinstance(given, Motion) and (perm is not None or src is given) else src
    if base.rotations is not None:
        notes.append("the source's joint rotations were dropped (positions are edited; exporters re-solve them)")
    if perm is not None:                                          # back to the given motion's joint order
        back = np.empty_like(out)
        back[:, perm] = out
        out = back
    report = EditReport(a, b, t, float(fps), k, max_out, speeds.start, speeds.stop, speeds.source_peak,
                        speeds.held_peak, speeds.ok, tuple(effects), ta, tb, counts[0], counts[1], tuple(dec),
                        tuple(notes), seam_limit_mps=speeds.limit, pose_from=pose_from,
                        decoder_pose_reached=dec_reach, frame_sources=frame_sources,
                        after_span="; then ".join(x for x in carry.after_span if x))
    for n in notes:                   # what went as asked, and how, is said at info level; the rest warns
        (log.info if n.startswith(_SAID_AT_INFO) else log.warning)("edit: %s", n)

    record = {"frames": [a, b], "blend": k, "instruction": instruction,
              "changes": [[CATEGORIES[g.category].name, CATEGORIES[g.category].spec.bin_labels[g.bin]]
                          for g in goals],
              "moves": [[m.kind, m.side, float(m.degrees), float(m.factor)] for m in asked.moves],
              "residual": residual, "seed": seed, "max_outside_change_m": max_out, "cleanup": cleanup,
              "pose_from": pose_from}
    retimed = None if np.array_equal(shown, np.arange(t, dtype=np.float64)) else shown
    if retimed is not None:                      # which source frame each frame shows (a pace re-timed it)
        record["source_time"] = [None if not np.isfinite(x) else round(float(x), 4) for x in retimed]
    if known:
        record["vocabulary"] = known[0].to_dict()
    meta = dict(base.metadata)
    meta["edits"] = list(meta.get("edits") or []) + [record]
    meta.update(edit=record, model_hash=model.model_hash, precision=model.precision)
    if caption and not meta.get("text"):
        meta["text"] = caption
    edited = replace(base, positions=out, rotations=None, metadata=meta)
    mf = model.fps
    recon = None if dec_before is None else Motion.from_joints(dec_before, fps=mf, **{**meta, "edit": None})
    decoded = None if dec_after is None else Motion.from_joints(dec_after, fps=mf, **meta)
    return EditResult(edited, base, recon, decoded, codes, pose, res, report, weights, retimed)
