"""The codes' side of an edit (paper Sec. III-H): the source tokenized, its pose codes changed over the span.

:func:`tokenize_motion` gives a motion's pose codes (frames 0, 4, …) and the tokenizer's residual indices;
:func:`edit_codes` makes the asked moves and labels on the canonical joints the codes describe, writes the
changed categories' bins into the span's pose-code frames, re-predicts the residual codes there with the Refine
Transformer (or keeps or drops them) and decodes before and after (:mod:`pgr2m.pipeline.edit` takes the
decoder's change where it reaches the asked targets).

Shapes: T frames, T′ pose-code frames, S stages, J = 22 joints, P = 392 codes.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.errors import InputError
from pgr2m.motion import Motion, resample_positions
from pgr2m.pipeline.edit_carry import pace_ease
from pgr2m.pipeline.generate import _refine_stage, decode_codes
from pgr2m.pipeline.label_moves import LabelGoal, solve_labels
from pgr2m.pipeline.locomotion import is_locomotion, locomote
from pgr2m.pipeline.pose_moves import PoseMove, move_joints, moved_categories
from pgr2m.pipeline.text_to_motion import TextToMotionModel, check_refine_guidance
from pgr2m.pipeline.threads import ThreadPlan, as_plan, stage_threads
from pgr2m.posecodes import CATEGORIES, MODEL_STRIDE, bins_to_multihot, multihot_to_bins, parse
from pgr2m.posecodes.parser import MIRRORED_CATEGORIES

__all__ = ["SourceCodes", "tokenize_motion", "CodeEdit", "edit_codes"]

log = logging.getLogger(__name__)


class SourceCodes(NamedTuple):
    """A tokenized motion: pose (T′, 392) bool, residual (S, T′) int64, text, and its canonical joints.

    The joints (4·T′, 22, 3) are the T2M ones the pose codes were parsed from (None: unknown; the codes are
    decoded for the body).
    """

    pose: torch.Tensor
    residual: torch.Tensor
    text: str
    joints: np.ndarray | None = None


def tokenize_motion(motion: Motion, model: TextToMotionModel, convention: str | None = None) -> SourceCodes:
    """Tokenize a motion: its pose codes (frames 0, 4, …) and the tokenizer's residual indices.

    The motion (T2M joints, any frame rate: resampled to the model's) is cut to the model's longest motion.
    """
    if motion.positions.shape[1] != 22:
        raise InputError(f"editing needs the 22-joint T2M skeleton; the motion has {motion.positions.shape[1]}")
    joints = motion.positions
    if abs(motion.fps - model.fps) > 1e-6:
        joints = resample_positions(joints, motion.fps, model.fps)
    feats = joints_to_features(joints)                                         # (T − 1, F)
    t = feats.shape[0] // MODEL_STRIDE * MODEL_STRIDE
    if t < MODEL_STRIDE:
        raise InputError(f"the motion is too short to edit ({joints.shape[0]} frames at {model.fps:g} fps); "
                         f"expected ≥ {MODEL_STRIDE + 1} frames")
    max_t = model.base.config.max_tokens * MODEL_STRIDE
    if t > max_t:
        log.info("the model codes the first %d of %d frames (its longest motion)", max_t, t)
    feats = feats[: min(t, max_t)]
    canon = features_to_joints(feats)                                           # the joints the codes describe
    pose = parse(canon, convention or model.pose_convention).multihot[::MODEL_STRIDE]                    # (T′, 392)
    norm = torch.from_numpy((feats - model.mean) / model.std).float()
    codes = model.tokenizer.encode(norm[None], pose[None].float())
    return SourceCodes(pose.bool(), codes.residual_indices[0].cpu(), str(motion.metadata.get("text", "")),
                       np.asarray(canon, dtype=np.float32))


class CodeEdit(NamedTuple):
    """PGR²M's edit of the codes: :func:`edit_codes`'s result."""

    codes: SourceCodes               # the source's codes (tokenized here when not given)
    pose: torch.Tensor | None        # edited pose codes (T′, P) bool; None: the span lies past the coded frames
    residual: torch.Tensor | None    # edited residual codes (S, T′), None for residual="drop"
    before: np.ndarray | None        # (4·T′, J, 3) the source codes decoded (model fps, canonical)
    after: np.ndarray | None         # (4·T′, J, 3) the edited codes decoded
    tokens: tuple[int, int]          # the span's pose-code frames [ta, tb)
    counts: tuple[int, int]          # pose-code bins and residual codes changed
    notes: list[str]


@torch.no_grad()
def edit_codes(src: Motion, codes: SourceCodes | None, model: TextToMotionModel, moves: Sequence[PoseMove],
               goals: Sequence[LabelGoal], a: int, b: int, text: str, residual: str, seed: int, greedy: bool,
               threads: int | ThreadPlan | None) -> CodeEdit:
    """Edit the codes over the span [a, b) of ``src`` (its frames) as PGR²M does → :class:`CodeEdit`.

    ``codes``: the source's, when it was given tokenized (None: tokenized here); ``moves`` the instruction's,
    ``goals`` the labels'; ``residual`` one of :data:`RESIDUAL_MODES`; ``seed`` and ``greedy`` the Refine
    Transformer's sampling.
    """
    notes = []
    if abs(src.fps - model.fps) > 1e-6:
        notes.append(f"the model's codes were made from the source resampled {src.fps:g} → {model.fps:g} fps; "
                     "the edited motion keeps the source's frames and rate")
    if codes is None:
        codes = tokenize_motion(src, model)
    tl = codes.pose.shape[0]
    r = model.fps / src.fps
    ta, tb = int(a * r) // MODEL_STRIDE, min(tl, -(-int(np.ceil(b * r)) // MODEL_STRIDE))
    if ta >= tb:
        notes.append("the span lies past the frames the model codes; PGR²M's decoder was not consulted")
        return CodeEdit(codes, None, None, None, None, (ta, ta), (0, 0), notes)
    bins = multihot_to_bins(codes.pose)
    new_bins = bins.clone()
    canon = codes.joints if codes.joints is not None else decode_codes(model, codes.pose, codes.residual,
                                                                       threads=threads)
    moved = np.asarray(canon, dtype=np.float64)
    fa, fb = ta * MODEL_STRIDE, min(tb * MODEL_STRIDE, moved.shape[0])
    loco = [m for m in moves if is_locomotion(m)]
    body = [m for m in moves if not is_locomotion(m)]
    for m in loco:                                     # the path and pace from the span on (carried past it)
        moved = locomote(moved, fa, fb, m, pace_ease(model.fps), fps=model.fps).joints
    if loco and fb < moved.shape[0]:                   # the frames after the span changed with it: their codes too
        tb = tl
    for m in body:
        moved = move_joints(moved, m, model.fps)
    cats = list(range(len(CATEGORIES))) if loco else moved_categories(body) if body else []
    if goals:                                          # the labels on the span's coded frames only
        moved[fa:fb] = solve_labels(moved[fa:fb], goals, np.eye(3), steps=150, fps=model.fps)
        cats = sorted(set(cats) | {g.category for g in goals})
    moved_bins = parse(moved.astype(np.float32), model.pose_convention).bins[::MODEL_STRIDE]
    stop = min(tb, moved_bins.shape[0])
    new_bins[ta:stop, cats] = moved_bins[ta:stop][:, cats].to(new_bins.dtype)
    for g in goals:                                   # the asked bin, exactly, in the model's convention
        gb = 2 - g.bin if model.pose_convention == "official" and g.category in MIRRORED_CATEGORIES else g.bin
        new_bins[ta:tb, g.category] = gb
    pose = bins_to_multihot(new_bins).bool()
    inside = torch.zeros(tl, dtype=torch.bool)
    inside[ta:tb] = True
    res = None
    if residual == "keep" or (residual == "refine" and model.tokenizer.num_stages == 0):
        res = codes.residual.clone()
    elif residual == "refine":
        if model.refine is None:
            raise InputError("residual='refine' needs a model with a refine Transformer; use 'keep' or 'drop'")
        plan = as_plan(threads)
        with stage_threads(plan, "text_encoder", 1, model.text_encoder.dim):
            cond = model.prefix([text], None, model.refine.config)
        gen = [torch.Generator().manual_seed(int(seed) * 2 + 1)]
        guidance = check_refine_guidance(model, None)
        with _refine_stage(plan, model, 1, cond.vectors.shape[1], tl, guidance):
            res = model.refine.predict(cond.vectors, cond.mask, pose[None], torch.tensor([tl]), greedy=greedy,
                                       generator=gen, keep=codes.residual[None], keep_mask=~inside[None],
                                       guidance=guidance)[0]
    before = decode_codes(model, codes.pose, None if residual == "drop" else codes.residual, threads=threads)
    after = decode_codes(model, pose, res, threads=threads)
    counts = (int((new_bins != bins).sum()), 0 if res is None else int((res != codes.residual).sum()))
    return CodeEdit(codes, pose, res, before, after, (ta, tb), counts, notes)
