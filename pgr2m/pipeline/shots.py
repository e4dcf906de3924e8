"""Shots longer than the model's window: one continuous motion from a timeline of prompts.

The base Transformer writes at most ``max_tokens`` pose-code frames (10 s for the shipped model) and always
from the start of a motion. A shot is a timeline ``"0-4: a person walks forward; 4-7: a person waves the right
hand; 7-12: a person bows"``; :func:`generate_shot` makes it one motion of any length:

1. each segment (a segment longer than the window is cut into chunks with the same prompt) is sampled by the
   base Transformer on its own prompt; a chunk that goes on with the same prompt gets the last C pose-code
   frames written so far as its **context** (the first C rows are those codes, fed instead of sampled,
   :meth:`~pgr2m.model.base_transformer.BaseTransformer.sample`), so a long walk keeps walking. A new prompt
   starts without context (:class:`ShotConfig`: given the last 0.8 s of a walk, a wave mostly went on walking);
2. backend ``"pgr2m"``: the refine Transformer predicts every chunk's residual codes in one batch, each chunk
   over its window (its C context frames and its own, its own prompt), keeping its own frames' codes;
3. all pose (and residual) codes are decoded **at once** by the tokenizer decoder (T′ = the whole shot): its
   convolutions see across every seam, and the root's velocity and heading features are integrated over the
   whole shot by :func:`pgr2m.data.features.features_to_joints`, so the root and heading are continuous.

4. a seam faster than the motion elsewhere is softened (:func:`pgr2m.pipeline.seams.soften_seams`; how long
   over is in its timeline record, ``seam_softened_s``) before the bones are made rigid and the clean-up runs.

Seams are checked by :func:`seam_report` (joint speed at each seam against the motion's own peak). Times are
rounded to whole pose-code frames (0.2 s at 20 fps); every segment is at least one frame long.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from pgr2m.cleanup import CleanupConfig
from pgr2m.data.features import features_to_joints, rigid_bones
from pgr2m.errors import InputError
from pgr2m.geometry.realise import realise
from pgr2m.motion import Motion
from pgr2m.pipeline.generate import (
    DEFAULT_CLEANUP,
    _base_stage,
    _generators,
    _refine_stage,
    cleaned_joints,
    cleanup_option,
    decode_features,
    prompt_guidance,
    vocabulary_matches,
)
from pgr2m.pipeline.seams import soften_seams
from pgr2m.pipeline.text_to_motion import (
    BACKENDS,
    TextToMotionModel,
    check_guidance,
    check_precision,
    check_refine_guidance,
)
from pgr2m.pipeline.threads import ThreadPlan, as_plan, stage_threads
from pgr2m.pipeline.timeline import ShotSegment, parse_timeline
from pgr2m.posecodes import MODEL_STRIDE, NUM_CODES

log = logging.getLogger(__name__)

__all__ = ["ShotSegment", "ShotConfig", "SeamReport", "parse_timeline", "generate_shot", "seam_report"]

@dataclass(frozen=True)
class ShotConfig:
    """How much of the motion so far each new chunk is given (C, pose-code frames; 4 = 0.8 s).

    ``context_tokens``: a chunk that goes on with the same prompt (a segment longer than the window), so a 60 s
    walk keeps walking; ``seam_context_tokens``: a chunk that starts a new prompt. Given the last 0.8 s of a
    walk, the next prompt mostly went on walking: of 25 two-segment pairs × 5 seeds, the second segment passed
    its probe 66/125 (PGR²M) and 65/125 (CoMo) against 120 and 115 given none; with none the seams are as
    smooth (124 and 120 of 125 no faster than the motion elsewhere, against 123 and 123) once
    :func:`pgr2m.pipeline.seams.soften_seams` has softened the few that are not
    (``bench/bench_shots.py --matrix``, 2026-12-25)."""

    context_tokens: int = 4
    seam_context_tokens: int = 0


@dataclass(frozen=True)
class SeamReport:
    """Peak joint speed (m/s, over joints) within ±``window`` frames of each seam, and elsewhere."""

    seam_frames: tuple[int, ...]
    seam_peak: tuple[float, ...]
    motion_peak: float
    root_jump: tuple[float, ...]          # root displacement across each seam frame (m), vs its median step
    median_root_step: float
    heading_jump: tuple[float, ...] = ()  # |Δ heading| (rad) across each seam frame, vs the largest elsewhere
    max_heading_step: float = 0.0

    @property
    def smooth(self) -> bool:
        """Whether no seam pops: no seam is faster than the motion elsewhere.

        That is joint speed at every seam no higher than the motion's own peak elsewhere, and the heading
        turning across a seam frame no faster than anywhere else.
        """
        return (all(p <= self.motion_peak for p in self.seam_peak)
                and all(h <= self.max_heading_step for h in self.heading_jump))


def _chunks(segments: list[ShotSegment], fps: float, window: int) -> list[tuple[int, int, int]]:
    """Cut the segments into chunks: (segment index, first token, token count) each.

    Times are rounded to pose-code frames; a segment longer than ``window`` tokens is cut into equal chunks.
    """
    ends = [round(s.end_s * fps / MODEL_STRIDE) for s in segments]
    out, start = [], 0
    for i, (seg, end) in enumerate(zip(segments, ends, strict=True)):
        n = end - start
        if n < 1:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g} is shorter than one pose-code "
                             f"frame ({MODEL_STRIDE / fps:g} s) after rounding")
        pieces = -(-n // window)
        for k in range(pieces):
            a, b = start + n * k // pieces, start + n * (k + 1) // pieces
            out.append((i, a, b - a))
        start = end
    return out


@torch.no_grad()
def generate_shot(timeline: str | list | list[ShotSegment], model=None, *, backend: str = "pgr2m",
                  seed: int = 0, greedy: bool = False, temperature: float = 1.0,
                  config: ShotConfig = ShotConfig(), cleanup: CleanupConfig | bool | None = DEFAULT_CLEANUP,
                  precision: str | None = None, guidance: float | None = None,
                  refine_guidance: float | None = None, threads: int | ThreadPlan | None = None,
                  strict_vocabulary: bool = False) -> Motion:
    """Generate one continuous motion for a timeline (see the module docstring).

    ``model``: a loaded ``TextToMotionModel``, a path or ``"default"``; ``cleanup`` as
    :func:`pgr2m.pipeline.generate.generate` (on by default, over the whole shot), and ``precision`` (None: the
    model's own); ``guidance`` ≠ 1: classifier-free guidance of the base Transformer for every segment (a base
    trained with ``--cond-drop``; None: the model's default, or a segment's measured one as
    :func:`pgr2m.pipeline.generate.generate` does, recorded in its timeline record),
    ``refine_guidance`` the same for the refine Transformer; ``threads`` as :func:`pgr2m.pipeline.generate.generate`
    (the same stages; thread counts do not change the numbers), ``strict_vocabulary`` as there (every segment's
    prompt checked before anything is made). Deterministic in ``seed``."""
    cleanup = cleanup_option(cleanup)
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r} is unknown; expected one of {list(BACKENDS)}")
    segments = (list(timeline) if isinstance(timeline, list) and timeline and
                isinstance(timeline[0], ShotSegment) else parse_timeline(timeline))
    if precision is not None:
        check_precision(precision)
    if not isinstance(model, TextToMotionModel):
        model = TextToMotionModel.load(model)
    model = model.with_precision(precision)
    default_guidance = check_guidance(model, guidance)
    refine_guidance = check_refine_guidance(model, refine_guidance)
    if backend == "pgr2m" and model.refine is None:
        raise InputError("this model has no refine Transformer; use backend 'como'")
    known = vocabulary_matches(model, [s.text for s in segments], backend, strict=strict_vocabulary)
    scales = prompt_guidance(model, known, guidance, len(segments))           # one per segment
    ctx_n, seam_n = int(config.context_tokens), int(config.seam_context_tokens)
    max_tokens = model.base.config.max_tokens
    for what, v in (("context_tokens", ctx_n), ("seam_context_tokens", seam_n)):
        if not 0 <= v < max_tokens:
            raise InputError(f"{what} must be in 0..{max_tokens - 1}; got {v}")
    ctx_max = max(ctx_n, seam_n)
    if backend == "pgr2m":
        max_tokens = min(max_tokens, model.refine.config.max_tokens)
    chunks = _chunks(segments, model.fps, max_tokens - ctx_max)
    refine = backend == "pgr2m" and model.tokenizer.num_stages > 0
    texts = list(dict.fromkeys(s.text for s in segments))                   # distinct prompts, encoded once
    row_of = {t: i for i, t in enumerate(texts)}
    plan = as_plan(threads)
    with stage_threads(plan, "text_encoder", len(texts), model.text_encoder.dim):
        base_cond = model.prefix(texts, None, model.base.config)             # (n_texts, L_c, D_text)
        rc = model.prefix(texts, None, model.refine.config) if refine else None
    gen_base = _generators([seed], 0)[0]
    pose = torch.zeros(0, NUM_CODES, dtype=torch.bool)                        # (T′ so far, 392)
    windows = []                                                              # (first T′ row, context rows)
    last_seg = None
    for seg_i, _, n in chunks:
        k = row_of[segments[seg_i].text]
        c = min(ctx_n if seg_i == last_seg else seam_n, pose.shape[0])      # the same prompt goes on; a new one
        last_seg = seg_i                                                     # starts on its own
        context = pose[pose.shape[0] - c:].unsqueeze(0) if c else None       # (1, C, 392)
        with _base_stage(plan, model, 1, scales[seg_i]):
            sample = model.base.sample(base_cond.vectors[k:k + 1], base_cond.mask[k:k + 1],
                                       lengths=torch.tensor([c + n]), greedy=greedy, temperature=temperature,
                                       generator=[gen_base], context=context, guidance=scales[seg_i])
        windows.append((pose.shape[0] - c, c))
        pose = torch.cat([pose, sample.codes[0, c: c + n]])
    residual = None
    if refine:   # every chunk at once: its window = its C context frames + its own, its own prompt
        idx = torch.tensor([row_of[segments[i].text] for i, _, _ in chunks])
        lengths = torch.tensor([c + n for (_, c), (_, _, n) in zip(windows, chunks, strict=True)])
        win = torch.zeros(len(chunks), int(lengths.max()), NUM_CODES, dtype=torch.bool)    # (B, T′, 392)
        for j, (a, _) in enumerate(windows):
            win[j, : int(lengths[j])] = pose[a: a + int(lengths[j])]
        gens = [torch.Generator().manual_seed((int(seed) * 2 + 1) * 7919 + j) for j in range(len(chunks))]
        with _refine_stage(plan, model, len(chunks), rc.vectors.shape[1], win.shape[1], refine_guidance):
            res = model.refine.predict(rc.vectors[idx], rc.mask[idx], win, lengths, greedy=greedy,
                                       temperature=temperature, generator=gens,
                                       guidance=refine_guidance)                            # (B, S, T′)
        residual = torch.cat([res[j, :, c: int(lengths[j])] for j, (_, c) in enumerate(windows)], 1)
    frames = [round(s.end_s * model.fps / MODEL_STRIDE) * MODEL_STRIDE for s in segments]
    moved = [(s.end_s, f / model.fps) for s, f in zip(segments, frames, strict=True)
             if abs(f / model.fps - s.end_s) > 1e-6]
    if moved:
        log.warning("shot: segment times are whole pose-code frames (%g s): %s", MODEL_STRIDE / model.fps,
                    ", ".join(f"{a:g} s → {b:g} s" for a, b in moved))
    feats = decode_features(model, pose, residual, backend, plan)     # the whole shot at once
    with stage_threads(plan, "joints"):
        soft = soften_seams(rigid_bones(features_to_joints(feats)), frames[:-1], model.fps)
        joints = cleaned_joints(model, realise(rigid_bones(soft.joints.astype(np.float32))), feats, cleanup)
    softened = soft.seconds
    records = []
    for i, s in enumerate(segments):
        rec = {"start_s": s.start_s, "end_s": s.end_s, "text": s.text,
               "frames": [frames[i - 1] if i else 0, frames[i]], "guidance": scales[i]}
        if i:
            rec["seam_softened_s"] = softened[i - 1]
        if known:
            rec["vocabulary"] = known[i].to_dict()
        records.append(rec)
    decoder = ("como-tokenizer" if model.decoder_for(backend) is not model.tokenizer else
               "pgr2m-tokenizer" + ("" if refine else " (pose codes only)"))
    text = "; ".join(f"{s.start_s:g}-{s.end_s:g}: {s.text}" for s in segments)
    return Motion.from_joints(joints, fps=model.fps, text=text, seed=seed, backend=backend, decoder=decoder,
                              model_hash=model.model_hash, precision=model.precision, tokens=int(pose.shape[0]),
                              greedy=bool(greedy), temperature=float(temperature), guidance=default_guidance,
                              timeline=records,
                              **({"refine_guidance": refine_guidance} if refine_guidance != 1.0 else {}),
                              context_tokens=ctx_n, seam_context_tokens=seam_n, cleanup=cleanup is not None,
                              requested_seconds=segments[-1].end_s)


def seam_report(motion: Motion, window: int = 4) -> SeamReport:
    """Joint speeds at a shot's seams (from its ``timeline`` metadata) against the rest of the motion."""
    p = np.asarray(motion.positions, dtype=np.float64)                      # (T, J, 3)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=-1).max(-1) * motion.fps  # (T − 1,) peak over joints
    seams = [int(r["frames"][0]) for r in motion.metadata.get("timeline", [])[1:]]
    near = np.zeros(speed.shape[0], dtype=bool)
    peaks = []
    for f in seams:
        a, b = max(0, f - window), min(speed.shape[0], f + window)
        near[a:b] = True
        peaks.append(float(speed[a:b].max()))
    rest = speed[~near] if (~near).any() else speed
    step = np.linalg.norm(np.diff(p[:, 0], axis=0), axis=-1)                  # (T − 1,) root step
    jumps = tuple(float(step[min(f, step.shape[0] - 1)]) for f in seams)
    hips = p[:, 2] - p[:, 1]                           # left hip → right hip: its yaw is the body's heading
    yaw = np.unwrap(np.arctan2(hips[:, 0], hips[:, 2]))
    turn = np.abs(np.diff(yaw))                                                # (T − 1,)
    at = [min(f, turn.shape[0] - 1) for f in seams]
    others = np.delete(turn, at) if turn.shape[0] > len(at) else turn
    return SeamReport(tuple(seams), tuple(peaks), float(rest.max()), jumps, float(np.median(step)),
                      tuple(float(turn[i]) for i in at), float(others.max()))
