"""Pose-code editing (paper Sec. III-H, IV-E; posecodes.md §5): change what a motion does over a span of frames.

``edit(motion, model, frames=(a, b), changes=["left elbow: straight"])`` or ``instruction="raise the left arm"``:

1. tokenize the source: joints → features (normalised) and pose codes at frames 0, 4, 8, … → the tokenizer's
   residual indices (eval mode);
2. change pose codes **only inside** the span's pose-code frames [a // 4, ⌈b / 4⌉): a spec sets a category to a
   bin, an instruction rule sets or shifts bins (:data:`RULES`, documented in ``docs/editing.md``);
3. residual codes (``residual="refine"``, the default, PGR²M-correct): **outside** the span bit-identical to the
   source; **inside** it re-predicted by the Refine Transformer, stage by stage, conditioned on the edited pose
   codes, the text and the kept codes. ``"keep"`` reuses the source residuals everywhere; ``"drop"`` decodes the
   pose codes alone, as the official notebook does (reference §5.2 step 6);
4. decode both the source codes and the edited codes; the report says how far the root-relative pose moved
   inside vs outside the span (the decoder is convolutional, so a little leaks across the span edges) and,
   separately, the root drift (the root path integrates velocities, so a change carries on after the span).

The source goes through the HumanML3D feature process, so the result is on the canonical T2M skeleton,
starting at the origin and facing +Z, at the model's 20 fps, and at most the model's longest motion.

Shapes: T frames, T′ (Tl) pose-code frames, S stages, C = 70 categories, P = 392 codes.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.errors import InputError
from pgr2m.motion import Motion
from pgr2m.pipeline.generate import TextToMotionModel, decode_codes, vocabulary_matches
from pgr2m.pipeline.pose_moves import PAIR_MOVES, PoseMove, pose_move_bins
from pgr2m.pipeline.threads import ThreadPlan, as_plan, stage_threads
from pgr2m.posecodes import CATEGORIES, MODEL_STRIDE, bins_to_multihot, multihot_to_bins, parse
from pgr2m.posecodes.editing import parse_edit_spec, resolve_category

__all__ = ["Change", "Rule", "RULES", "Instruction", "parse_instruction", "SourceCodes", "EditReport", "EditResult",
           "edit", "tokenize_motion", "RESIDUAL_MODES"]

RESIDUAL_MODES = ("refine", "keep", "drop")

log = logging.getLogger(__name__)


class Change(NamedTuple):
    """Set ``category`` to ``bin`` (``shift`` = 0), or move its bin by ``shift`` (``bin`` None), clamped."""

    category: int
    bin: int | None
    shift: int = 0


# ------------------------------------------------------------------------------- instruction rules

@dataclass(frozen=True)
class Target:
    """One category a rule touches. ``category`` may hold ``{side}``; ``label`` sets, ``shift`` moves bins."""

    category: str
    label: str | None = None
    shift: int = 0


@dataclass(frozen=True)
class Rule:
    """``pattern`` (a regex over the lower-cased instruction; group ``side`` = left/right/both) → code targets
    and/or a pose move (:class:`~pgr2m.pipeline.pose_moves.PoseMove` kind ``move``, per side, ``degrees`` for a bend).

    "more"/"a lot"/"much" doubles shifts and degrees; "less"/"a bit"/"slightly" inverts them (``less_inverts``)
    or halves them."""

    name: str
    pattern: str
    targets: tuple[Target, ...] = ()
    less_inverts: bool = False
    move: str | None = None
    degrees: float = 0.0


_SIDE = r"(?:the\s+|your\s+|his\s+|her\s+)?(?P<side>left|right|both)?\s*"
RULES: tuple[Rule, ...] = (
    Rule("raise arm", rf"\b(?:raise|lift|put up|hold up)\s+{_SIDE}(?:arm|hand)s?\b", move="arm up"),
    Rule("lower arm", rf"\b(?:lower|drop|put down)\s+{_SIDE}(?:arm|hand)s?\b", move="arm down"),
    Rule("bend knee", rf"\bbend\s+{_SIDE}(?:knee|leg)s?\b", less_inverts=True, move="knee bend", degrees=30.0),
    Rule("straighten knee", rf"\bstraighten\s+{_SIDE}(?:knee|leg)s?\b", move="knee straight"),
    Rule("bend elbow", rf"\bbend\s+{_SIDE}(?:elbow|arm)s?\b", less_inverts=True, move="elbow bend",
         degrees=30.0),
    Rule("straighten elbow", rf"\bstraighten\s+{_SIDE}(?:elbow|arm)s?\b", move="elbow straight"),
    Rule("hands closer to body", r"\b(?:hands?|arms?)\b.*\bclose(?:r)?\s+to\s+(?:the\s+)?(?:body|torso|chest)\b",
         move="hands in"),
    Rule("hands away from body", r"\b(?:hands?|arms?)\b.*\b(?:away|further|farther)\s+from\s+(?:the\s+)?body\b",
         move="hands out"),
    Rule("hands together", r"\bhands?\s+(?:closer\s+)?together\b", move="hands together"),
    Rule("hands apart", r"\bhands?\s+(?:further\s+|farther\s+|wider\s+)?apart\b", move="hands apart"),
    Rule("feet apart", r"\b(?:feet|legs)\s+(?:further\s+|wider\s+)?apart\b|\bwider\s+stance\b",
         move="feet apart"),
    Rule("feet together", r"\b(?:feet|legs)\s+together\b", move="feet together"),
    Rule("lift foot", rf"\b(?:lift|raise)\s+{_SIDE}(?:foot|feet)\b", move="foot up"),
    Rule("lean forward", r"\blean(?:s|ing)?\s+forward\b", move="lean forward"),
    Rule("stand upright", r"\b(?:stand|stay|keep)\s+(?:up\s*right|upright|straight)\b|\bupright\b",
         move="upright"),
)

_BOTH_LEGS = {"knee bend": "knees bend", "knee straight": "knees straight"}
_MORE = re.compile(r"\b(?:more|a lot|much|further|deeper)\b")
_LESS = re.compile(r"\b(?:less|slightly|a bit|a little)\b")


class Instruction(NamedTuple):
    """What an instruction asks for: code changes (set / shift a category) and pose moves (every current rule)."""

    changes: list[Change]
    moves: list[PoseMove]


def parse_instruction(instruction: str) -> Instruction:
    """Words → changes and pose moves, with no LLM: every matching rule of :data:`RULES` contributes.

    A side ("left", "right", "both", or none = both) fills ``{side}`` and picks the moved arm(s); "more"/"a lot"
    doubles shifts and degrees, "less"/"slightly" inverts a bend rule's (bend less = open up a little) or halves
    others.
    """
    text = re.sub(r"\s+", " ", instruction.lower().strip())
    changes: list[Change] = []
    moves: list[PoseMove] = []
    for rule in RULES:
        for m in re.finditer(rule.pattern, text):
            side = m.groupdict().get("side") or "both"
            sides = ("left", "right") if side == "both" else (side,)
            factor = 2 if _MORE.search(text) else 1
            if _LESS.search(text):
                factor = -1 if rule.less_inverts else 0.5
            kind = _BOTH_LEGS.get(rule.move) if side == "both" else None
            if kind is not None:                     # both knees: a crouch (or standing up), not two kicks
                moves.append(PoseMove(kind, "both", rule.degrees * factor, abs(factor)))
            elif rule.move in PAIR_MOVES:
                moves.append(PoseMove(rule.move, "both", 0.0, abs(factor)))
            elif rule.move is not None:
                moves.extend(PoseMove(rule.move, s, rule.degrees * factor, abs(factor)) for s in sides)
            for t in rule.targets:
                for s in (sides if "{side}" in t.category else ("",)):
                    cat = resolve_category(t.category.format(side=s))
                    if t.label is not None:
                        changes.append(Change(cat, parse_edit_spec(f"{CATEGORIES[cat].name}: {t.label}")[1]))
                    else:
                        shift = int(round(t.shift * factor)) or (1 if t.shift > 0 else -1)
                        changes.append(Change(cat, None, shift))
    if not changes and not moves:
        raise InputError(f"no editing rule matches {instruction!r}; see docs/editing.md for the vocabulary "
                         "(e.g. 'raise the left arm', 'bend the knees more', 'keep the hands closer to the body'), "
                         "or use --set '<category>: <label>'")
    return Instruction(changes, moves)


# ----------------------------------------------------------------------------------- tokenizing

class SourceCodes(NamedTuple):
    """A tokenized motion: pose (T′, 392) bool, residual (S, T′) int64, text, and the canonical T2M joints
    (4·T′, 22, 3) the pose codes were parsed from (None: unknown; pose moves then start from the decoded codes)."""

    pose: torch.Tensor
    residual: torch.Tensor
    text: str
    joints: np.ndarray | None = None


def tokenize_motion(motion: Motion, model: TextToMotionModel, convention: str | None = None) -> SourceCodes:
    """Motion (T2M joints) → its pose codes (frames 0, 4, …) and the tokenizer's residual indices."""
    if motion.positions.shape[1] != 22:
        raise InputError(f"editing needs the 22-joint T2M skeleton; the motion has {motion.positions.shape[1]}")
    joints = motion.positions
    if abs(motion.fps - model.fps) > 1e-6:
        from pgr2m.data.retarget import resample

        joints = resample(joints, motion.fps, model.fps)
    feats = joints_to_features(joints)                                         # (T − 1, F)
    t = feats.shape[0] // MODEL_STRIDE * MODEL_STRIDE
    if t < MODEL_STRIDE:
        raise InputError(f"the motion is too short to edit ({joints.shape[0]} frames); expected ≥ 5 frames")
    max_t = model.base.config.max_tokens * MODEL_STRIDE
    if t > max_t:
        log.warning("editing the first %d of %d frames (the model's longest motion)", max_t, t)
    feats = feats[: min(t, max_t)]
    canon = features_to_joints(feats)                                           # the joints the codes describe
    pose = parse(canon, convention or model.pose_convention).multihot[::MODEL_STRIDE]                    # (T′, 392)
    norm = torch.from_numpy((feats - model.mean) / model.std).float()
    codes = model.tokenizer.encode(norm[None], pose[None].float())
    return SourceCodes(pose.bool(), codes.residual_indices[0].cpu(), str(motion.metadata.get("text", "")),
                       np.asarray(canon, dtype=np.float32))


# --------------------------------------------------------------------------------------- editing

@dataclass(frozen=True)
class EditReport:
    """Token span [token_start, token_stop) = frames [frame_start, frame_stop); displacement in metres."""

    token_start: int
    token_stop: int
    frame_start: int
    frame_stop: int
    pose_codes_changed: int       # (frame, category) pairs whose code changed
    residual_codes_changed: int   # (stage, frame) pairs whose code changed (0 outside the span by design)
    moved_inside_m: float         # mean root-relative joint displacement, edited vs reconstruction, in the span
    moved_outside_m: float        # … outside the span
    max_outside_m: float          # largest per-frame mean outside the span
    root_drift_m: float           # largest root displacement (the root path is integrated: it carries past the span)

    def summary(self) -> str:
        return (f"frames {self.frame_start}:{self.frame_stop} (pose-code frames {self.token_start}:"
                f"{self.token_stop}): {self.pose_codes_changed} pose codes and {self.residual_codes_changed} "
                f"residual codes changed; the pose moved {self.moved_inside_m:.3f} m inside the span, "
                f"{self.moved_outside_m:.3f} m outside (max {self.max_outside_m:.3f} m); "
                f"root drift {self.root_drift_m:.3f} m")


class EditResult(NamedTuple):
    motion: Motion            # the edited motion
    reconstruction: Motion    # the source codes decoded the same way (the fair "before")
    source: SourceCodes
    pose: torch.Tensor        # edited pose codes (T′, 392) bool
    residual: torch.Tensor | None  # edited residual codes (S, T′), None for residual="drop"
    report: EditReport


def _apply(bins: torch.Tensor, changes: Sequence[Change], start: int, stop: int) -> torch.Tensor:
    out = bins.clone()
    for c in changes:
        n = CATEGORIES[c.category].num_bins
        if c.bin is not None:
            out[start:stop, c.category] = int(c.bin)
        else:
            out[start:stop, c.category] = (out[start:stop, c.category] + c.shift).clamp(0, n - 1)
    return out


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


@torch.no_grad()
def edit(source: Motion | SourceCodes, model: TextToMotionModel | str | os.PathLike | None = "default", *, frames: tuple[int, int] | None = None,
         changes: Sequence[str | Change | tuple[int, int]] = (), instruction: str | None = None,
         text: str | None = None, residual: str = "refine", seed: int = 0, greedy: bool = True,
         threads: int | ThreadPlan | None = None) -> EditResult:
    """Edit ``source`` over ``frames`` = (start, stop) motion frames (half-open; None = the whole motion).
    ``model``: a loaded model, a path, or ``"default"`` (the built-in model). ``threads``: a count for every
    stage, or a :class:`~pgr2m.pipeline.threads.ThreadPlan` (default: chosen per stage)."""
    if not isinstance(model, TextToMotionModel):
        model = TextToMotionModel.load(model)
    if residual not in RESIDUAL_MODES:
        raise InputError(f"residual mode {residual!r} is unknown; expected one of {list(RESIDUAL_MODES)}")
    codes = source if isinstance(source, SourceCodes) else tokenize_motion(source, model)
    asked = parse_instruction(instruction) if instruction else Instruction([], [])
    todo = _changes(changes) + asked.changes
    if not todo and not asked.moves:
        raise InputError("nothing to edit: give at least one change ('left elbow: straight') or an instruction")
    tl = codes.pose.shape[0]
    a, b = (0, tl * MODEL_STRIDE) if frames is None else frames
    if not (0 <= a < b) or a >= tl * MODEL_STRIDE:
        raise InputError(f"frames {a}:{b} are not a span inside the motion's {tl * MODEL_STRIDE} frames "
                         "(expected 0 <= start < stop)")
    ta, tb = a // MODEL_STRIDE, min(tl, -(-b // MODEL_STRIDE))
    bins = multihot_to_bins(codes.pose)
    new_bins = bins.clone()
    if asked.moves:                     # arm rules: the codes of the moved body, then the explicit changes
        joints = codes.joints if codes.joints is not None else decode_codes(model, codes.pose, codes.residual,
                                                                            threads=threads)
        moved, cats = pose_move_bins(joints, asked.moves, model.pose_convention, MODEL_STRIDE)
        stop = min(tb, moved.shape[0])
        new_bins[ta:stop, cats] = torch.from_numpy(moved[ta:stop][:, cats]).to(new_bins.dtype)
    new_bins = _apply(new_bins, todo, ta, tb)
    pose = bins_to_multihot(new_bins).bool()
    inside = torch.zeros(tl, dtype=torch.bool)
    inside[ta:tb] = True
    res = None
    known = vocabulary_matches(model, [text]) if text is not None else None    # a new caption: is it known?
    if residual == "keep" or (residual == "refine" and model.tokenizer.num_stages == 0):
        res = codes.residual.clone()
    elif residual == "refine":
        if model.refine is None:
            raise InputError("residual='refine' needs a model with a refine Transformer; use 'keep' or 'drop'")
        prompt = text if text is not None else codes.text
        plan = as_plan(threads)
        with stage_threads(plan, "text_encoder", 1, model.text_encoder.dim):
            cond = model.prefix([prompt], None, model.refine.config)
        gen = [torch.Generator().manual_seed(int(seed) * 2 + 1)]
        with stage_threads(plan, "refine", cond.vectors.shape[1] + 1 + tl, model.refine.config.width):
            res = model.refine.predict(cond.vectors, cond.mask, pose[None], torch.tensor([tl]), greedy=greedy,
                                       generator=gen, keep=codes.residual[None], keep_mask=~inside[None])[0]
    src_res = None if residual == "drop" else codes.residual
    before = decode_codes(model, codes.pose, src_res, threads=threads)
    after = decode_codes(model, pose, res, threads=threads)
    local = (after - after[:, :1]) - (before - before[:, :1])                   # root-relative pose change
    d = np.linalg.norm(local, axis=-1).mean(-1)                                  # (T,) mean over joints
    drift = float(np.linalg.norm(after[:, 0] - before[:, 0], axis=-1).max())
    fa, fb = ta * MODEL_STRIDE, tb * MODEL_STRIDE
    out_mask = np.ones(d.shape[0], dtype=bool)
    out_mask[fa:fb] = False
    report = EditReport(ta, tb, fa, fb, int((new_bins != bins).sum()),
                        0 if res is None else int((res != codes.residual).sum()),
                        float(d[fa:fb].mean()), float(d[out_mask].mean()) if out_mask.any() else 0.0,
                        float(d[out_mask].max()) if out_mask.any() else 0.0, drift)
    meta = dict(source.metadata) if isinstance(source, Motion) else {"text": codes.text}
    meta.update(edit={"frames": [fa, fb], "changes": [list(map(lambda v: v if v is None else int(v), c))
                                                       for c in todo],
                      "moves": [[m.kind, m.side, float(m.degrees), float(m.factor)] for m in asked.moves],
                      "instruction": instruction, "residual": residual, "seed": seed,
                      **({"vocabulary": known[0].to_dict()} if known else {})},
                model_hash=model.model_hash)
    fps = model.fps
    return EditResult(Motion.from_joints(after, fps=fps, **meta),
                      Motion.from_joints(before, fps=fps, **{**meta, "edit": None}), codes, pose, res, report)
