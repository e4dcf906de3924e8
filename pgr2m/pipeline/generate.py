"""Text → motion (paper Sec. III-H; official code): the whole PGR²M pipeline behind one call.

``generate(texts, model=…)``:

1. text → condition prefix (the model's text encoder: sentence [+ keywords | word tokens]);
2. Base Transformer → pose-code frames until END, or exactly the requested length (``seconds``);
3. Refine Transformer → S residual codes per frame, stage by stage (backend ``"pgr2m"`` only);
4. tokenizer decoder on Σ pose codes + Σ residual codes (``"como"``: pose codes alone, CoMo / "Ours (Base)");
5. de-normalise with the training data's mean/std, recover joints
(:func:`pgr2m.data.features.features_to_joints`) and fix
   the bone lengths to the canonical skeleton (:func:`pgr2m.data.features.rigid_bones`: generated RIC
   positions stretch);
6. clean up (on by default; :mod:`pgr2m.cleanup`): planted feet, a floor at y = 0, no jitter.

Seeds: the k-th motion of a prompt is drawn with seed ``seed + k`` from generators of its own, so any motion
can be reproduced alone (``seed=s + k, n=1``) and does not depend on the other prompts of the call.

The model (:class:`~pgr2m.pipeline.text_to_motion.TextToMotionModel`: its parts, loading, precision and
guidance checks) is :mod:`pgr2m.pipeline.text_to_motion`; its names are importable from here as well.
``generate(..., precision="int8")`` samples with int8 Transformers; every motion records its ``precision``.
"""

from __future__ import annotations

import itertools
import logging
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.cleanup import CleanupConfig, cleanup_motion
from pgr2m.data.features import features_to_joints, rigid_bones
from pgr2m.errors import InputError
from pgr2m.geometry.realise import realise
from pgr2m.motion import Motion
from pgr2m.pipeline.text_to_motion import (
    BACKENDS,
    BASE_KIND,
    FPS,
    PRECISIONS,
    REFINE_KIND,
    TextToMotionModel,
    check_guidance,
    check_precision,
    check_refine_guidance,
)
from pgr2m.pipeline.threads import ThreadPlan, as_plan, stage_threads
from pgr2m.pipeline.vocabulary import PromptMatch
from pgr2m.posecodes import MODEL_STRIDE

__all__ = ["TextToMotionModel", "GeneratedCodes", "generate", "generate_codes", "decoded_joints", "vocabulary_matches",
           "BACKENDS", "BASE_KIND", "REFINE_KIND", "FPS", "PRECISIONS", "check_precision", "check_guidance",
           "check_refine_guidance", "prompt_guidance", "measured_lengths", "cleanup_option", "decoded_motion",
           "Decoded"]

log = logging.getLogger(__name__)

DEFAULT_CLEANUP = CleanupConfig(measure=False)  # generate cleans up by default (its report is not kept)


def cleanup_option(cleanup: CleanupConfig | bool | None) -> CleanupConfig | None:
    """Return the clean-up a ``cleanup`` argument asks for: a config, True (the default one), False or None (off)."""
    if cleanup is None or cleanup is False:
        return None
    if cleanup is True:
        return DEFAULT_CLEANUP
    if isinstance(cleanup, CleanupConfig):
        return cleanup
    raise InputError(f"cleanup must be True, False, None or a CleanupConfig; got {cleanup!r:.60}")


@dataclass(frozen=True)
class GeneratedCodes:
    """Codes of one batch: pose (B, T′, 392) bool, residual (B, S, T′) int64 or None, lengths (B,) int64."""

    pose: torch.Tensor
    residual: torch.Tensor | None
    lengths: torch.Tensor


def _generators(seeds: Sequence[int], stream: int) -> list[torch.Generator]:
    # stream 0 = base, 1 = refine: independent draws from one user seed
    return [torch.Generator().manual_seed((int(s) * 2 + stream) % (2**63)) for s in seeds]


def _base_stage(plan: ThreadPlan, model: TextToMotionModel, batch: int, guidance: float, use_cache: bool = True,
                timings: dict[str, float] | None = None):
    """Return :func:`stage_threads` for the base sampler of ``batch`` texts.

    Each cached step has B rows (2B guided); a float32 step of one row multiplies through NumPy
    (:class:`pgr2m.model.blocks.StepLinear`)."""
    rows = batch * (2 if guidance != 1.0 else 1)
    numpy_rows = rows == 1 and use_cache and model.precision == "fp32"
    return stage_threads(plan, "base", rows, model.base.config.width, timings, numpy_rows=numpy_rows)


def _refine_stage(plan: ThreadPlan, model: TextToMotionModel, batch: int, prefix_len: int, tokens: int,
                  guidance: float, timings: dict[str, float] | None = None):
    """Return :func:`stage_threads` for the refine Transformer's passes: B × (L_c + 1 + T′) rows (twice guided)."""
    rows = batch * (prefix_len + 1 + tokens) * (2 if guidance != 1.0 else 1)
    return stage_threads(plan, "refine", rows, model.refine.config.width, timings)


@torch.no_grad()
def generate_codes(model: TextToMotionModel, texts: Sequence[str], seeds: Sequence[int], *,
                   backend: str = "pgr2m", tokens: int | None = None, greedy: bool = False,
                   temperature: float = 1.0, keywords: Sequence[Sequence[str]] | None = None,
                   use_cache: bool = True, guidance: float | None = None, threads: int | ThreadPlan | None = None,
                   timings: dict[str, float] | None = None, precision: str | None = None,
                   refine_guidance: float | None = None) -> GeneratedCodes:
    """Sample pose (and residual) codes for a batch of texts, one seed per text.

    ``guidance`` ≠ 1: classifier-free guidance of the base Transformer (a base trained with
    ``--cond-drop``; None: the model's default, :attr:`TextToMotionModel.guidance`); ``refine_guidance`` the
    same for the refine Transformer's residual codes (:func:`check_refine_guidance`). ``threads``: a count for
    every stage or a :class:`~pgr2m.pipeline.threads.ThreadPlan`
    (default: per stage, :mod:`pgr2m.pipeline.threads`); ``timings`` (stage → seconds) accumulates each
    stage's wall time. ``precision`` (:data:`PRECISIONS`; None: the model's own) of the base and refine
    Transformers (:meth:`TextToMotionModel.with_precision`)."""
    model = model.with_precision(precision)
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r} is unknown; expected one of {list(BACKENDS)}")
    guidance = check_guidance(model, guidance)
    refine_guidance = check_refine_guidance(model, refine_guidance)
    if backend == "pgr2m" and model.refine is None:
        raise InputError("this model has no refine Transformer (a 'train base' run); use backend 'como' or "
                         "pass a 'train refine' run")
    plan = as_plan(threads)
    b = len(texts)
    refining = backend == "pgr2m" and model.tokenizer.num_stages > 0
    with stage_threads(plan, "text_encoder", b, model.text_encoder.dim, timings):
        cond = model.prefix(texts, keywords, model.base.config)
        rc = model.prefix(texts, keywords, model.refine.config) if refining else None
    lengths = torch.full((b,), tokens, dtype=torch.long) if tokens is not None else None
    with _base_stage(plan, model, b, guidance, use_cache, timings):
        sample = model.base.sample(cond.vectors, cond.mask, lengths=lengths, greedy=greedy,
                                   temperature=temperature, generator=_generators(seeds, 0),
                                   use_cache=use_cache, guidance=guidance)
    residual = None
    if refining:
        with _refine_stage(plan, model, b, rc.vectors.shape[1], sample.codes.shape[1], refine_guidance, timings):
            residual = model.refine.predict(rc.vectors, rc.mask, sample.codes, sample.lengths, greedy=greedy,
                                            temperature=temperature, generator=_generators(seeds, 1),
                                            guidance=refine_guidance)
    return GeneratedCodes(sample.codes, residual, sample.lengths)


def decode_features(model: TextToMotionModel, pose: torch.Tensor, residual: torch.Tensor | None,
                    backend: str = "pgr2m", threads: int | ThreadPlan | None = None,
                    timings: dict[str, float] | None = None) -> np.ndarray:
    """Decode one motion's codes to de-normalised features (T, F).

    Pose (T′, 392), residual (S, T′) or None, decoded by ``model.decoder_for(backend)``.
    ``threads``/``timings``: as :func:`generate_codes` (stage ``decode``)."""
    plan = as_plan(threads)
    tok = model.decoder_for(backend)
    with stage_threads(plan, "decode", pose.shape[0] * 4, tok.config.codec().width, timings):
        feats = tok.decode(pose[None].float(), None if residual is None else residual[None])[0]
    return feats.cpu().numpy() * model.std + model.mean                 # de-normalise (T, F)


def decoded_joints(features: np.ndarray) -> np.ndarray:
    """Joints (T, J, 3) from decoded features (T, F) as ``generate`` makes them before clean-up.

    The canonical bone lengths (:func:`pgr2m.data.features.rigid_bones`), realised on the rig the exporters write.
    """
    return realise(rigid_bones(features_to_joints(features)))


def decode_codes(model: TextToMotionModel, pose: torch.Tensor, residual: torch.Tensor | None,
                 backend: str = "pgr2m", threads: int | ThreadPlan | None = None,
                 timings: dict[str, float] | None = None, cleanup: CleanupConfig | None = None) -> np.ndarray:
    """Decode one motion's codes to joints (T, J, 3), rigid and realised on the exporters' rig.

    Pose (T′, 392), residual (S, T′) or None, decoded by ``model.decoder_for(backend)``, with the canonical
    bone lengths (:func:`pgr2m.data.features.rigid_bones`), realised on the rig the exporters write
    (:func:`pgr2m.geometry.realise.realise`: exports match exactly), then with ``cleanup`` planted feet on
    a floor (:func:`pgr2m.cleanup.cleanup_motion`, told the model's own foot-contact features; its result is
    the rig's again). ``threads``/``timings``: as :func:`generate_codes` (stages ``decode`` and ``joints``)."""
    return decoded_motion(model, pose, residual, backend, threads, timings, cleanup).joints


class Decoded(NamedTuple):
    """One motion decoded from its codes: joints (T, J, 3) and the model's foot contacts (T, 4)."""

    joints: np.ndarray
    contacts: np.ndarray


def decoded_motion(model: TextToMotionModel, pose: torch.Tensor, residual: torch.Tensor | None,
                   backend: str = "pgr2m", threads: int | ThreadPlan | None = None,
                   timings: dict[str, float] | None = None, cleanup: CleanupConfig | None = None) -> Decoded:
    """:func:`decode_codes`, keeping the model's own foot-contact features (the last four of its features)."""
    plan = as_plan(threads)
    feats = decode_features(model, pose, residual, backend, plan, timings)
    with stage_threads(plan, "joints", timings=timings):
        return Decoded(cleaned_joints(model, decoded_joints(feats), feats, cleanup), feats[:, -4:])


def cleaned_joints(model: TextToMotionModel, joints: np.ndarray, features: np.ndarray,
                   cleanup: CleanupConfig | None) -> np.ndarray:
    """Return decoded ``joints`` (T, J, 3) cleaned up with ``cleanup`` (None: as they are).

    The clean-up is told the model's own foot-contact features (the last four of ``features``, (T, F)) and puts
    its result back on the rig (``CleanupConfig.realise``)."""
    if cleanup is None:
        return joints
    return cleanup_motion(Motion.from_joints(joints, fps=model.fps), cleanup,
                          contacts=features[:, -4:]).motion.positions


def check_seconds(model: TextToMotionModel, seconds: float | None) -> int | None:
    """Return the pose-code frames ``seconds`` asks of ``model`` (None: END decides); InputError when it cannot."""
    if seconds is None:
        return None
    if isinstance(seconds, bool) or not isinstance(seconds, numbers.Real):
        raise InputError(f"seconds must be a number; got {seconds!r}")
    seconds = float(seconds)
    if not (math.isfinite(seconds) and seconds > 0):
        raise InputError(f"seconds must be > 0; got {seconds}")
    tokens = max(1, round(seconds * model.fps / MODEL_STRIDE))
    if tokens > model.base.config.max_tokens:
        raise InputError(f"{seconds:g} s is longer than this model's maximum of {model.max_seconds:g} s; a longer "
                         "shot is a timeline (generate --timeline '0-6: …; 6-12: …', pgr2m.generate_shot)")
    return tokens


def generate(texts: str | Sequence[str], model: TextToMotionModel | str | os.PathLike | None = "default", *,
             backend: str = "pgr2m", seconds: float | None = None, seed: int = 0, n: int = 1,
             greedy: bool = False, temperature: float = 1.0,
             keywords: Sequence[Sequence[str]] | None = None, use_cache: bool = True,
             batch_size: int = 32, guidance: float | None = None, threads: int | ThreadPlan | None = None,
             timings: dict[str, float] | None = None,
             cleanup: CleanupConfig | bool | None = DEFAULT_CLEANUP, precision: str | None = None,
             refine_guidance: float | None = None, strict_vocabulary: bool = False) -> list[Motion]:
    """Generate ``n`` motions per text (text-major order).

    ``seconds`` fixes the length (rounded to whole 0.2 s pose-code frames); otherwise END decides. Sampling
    is per-category softmax at ``temperature`` (the reference's test setting) unless ``greedy``;
    ``guidance``, ``refine_guidance``, ``threads`` and ``timings`` see :func:`generate_codes`; with ``guidance``
    left out, a prompt of an (action, style) whose guidance was measured on this model samples with that one
    (:func:`prompt_guidance`), recorded in its metadata, and with no ``seconds`` at the length that guidance was
    measured at (:func:`measured_lengths`). ``model`` is a loaded model, a path, or ``"default"`` (the built-in
    model, also when left out). ``cleanup`` (on by default; None or False: off, True: the default) plants the
    feet on a floor and removes jitter (:mod:`pgr2m.cleanup`). ``precision``: ``"fp32"`` (exact; the default of a
    model loaded without one) or ``"int8"`` (:data:`PRECISIONS`; None: the model's own), recorded in each
    motion's metadata. ``strict_vocabulary``: refuse, before generating, any text the
    model does not know or was measured to do poorly (:func:`vocabulary_matches`); otherwise each is warned
    about and recorded in its motion's metadata."""
    cleanup = cleanup_option(cleanup)
    if isinstance(texts, str):
        texts = [texts]
    if not isinstance(texts, (list, tuple)) or not all(isinstance(t, str) for t in texts):
        raise InputError(f"generate's texts are a prompt or a list of prompts (str); got {texts!r:.80}")
    texts = [t.strip() for t in texts]
    if not texts or any(not t for t in texts):
        raise InputError("generate needs at least one non-empty text")
    from pgr2m.pipeline.timeline import looks_like_timeline

    shot = next((t for t in texts if looks_like_timeline(t)), None)
    if shot is not None:
        raise InputError(f"{shot!r:.60} is a timeline, not a prompt: make it with pgr2m.generate_shot (the CLI's "
                         "generate --timeline)")
    for name, value in (("n", n), ("seed", seed), ("batch_size", batch_size)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise InputError(f"{name} must be a whole number; got {value!r}")
    if n < 1:
        raise InputError(f"n must be ≥ 1; got {n}")
    if keywords is not None and len(keywords) != len(texts):
        raise InputError(f"got {len(keywords)} keyword lists for {len(texts)} texts")
    if precision is not None:
        check_precision(precision)
    if not isinstance(model, TextToMotionModel):
        model = TextToMotionModel.load(model)
    model = model.with_precision(precision)
    check_guidance(model, guidance)
    refine_guidance = check_refine_guidance(model, refine_guidance)
    tokens = check_seconds(model, seconds)
    known = vocabulary_matches(model, texts, backend, strict=strict_vocabulary)
    scales = prompt_guidance(model, known, guidance, len(texts))
    lengths, measured_at = measured_lengths(model, known, guidance, seconds, len(texts))
    jobs = [(i, k) for i in range(len(texts)) for k in range(n)]
    chunks = []                      # batches of one guidance and length each (consecutive texts share them)
    for _, same in itertools.groupby(jobs, key=lambda j: (scales[j[0]], lengths[j[0]])):
        same = list(same)
        chunks += [same[start: start + batch_size] for start in range(0, len(same), batch_size)]
    out: list[Motion] = []
    for chunk in chunks:
        codes = generate_codes(model, [texts[i] for i, _ in chunk], [seed + k for _, k in chunk],
                               backend=backend, tokens=tokens if tokens is not None else lengths[chunk[0][0]],
                               greedy=greedy, temperature=temperature,
                               keywords=None if keywords is None else [keywords[i] for i, _ in chunk],
                               use_cache=use_cache, guidance=scales[chunk[0][0]], threads=threads, timings=timings,
                               refine_guidance=refine_guidance)
        for row, (i, k) in enumerate(chunk):
            tl = int(codes.lengths[row])
            res = None if codes.residual is None else codes.residual[row, :, :tl]
            joints, feet = decoded_motion(model, codes.pose[row, :tl], res, backend, threads, timings, cleanup)
            # left raw: the model's own foot contacts go with it, so that `pgr2m cleanup` later is this clean-up
            contacts = {} if cleanup is not None else {"foot_contacts": np.round(feet, 4).tolist()}
            decoder = ("como-tokenizer" if model.decoder_for(backend) is not model.tokenizer else
                       "pgr2m-tokenizer" + (" (pose codes only)" if res is None else ""))
            out.append(Motion.from_joints(
                joints, fps=model.fps, text=texts[i], seed=seed + k, backend=backend, decoder=decoder,
                model_hash=model.model_hash, tokens=tl, greedy=bool(greedy), temperature=float(temperature),
                guidance=scales[i], cleanup=cleanup is not None, precision=model.precision,
                **({"refine_guidance": float(refine_guidance)} if refine_guidance != 1.0 else {}),
                requested_seconds=seconds, keywords=list(keywords[i]) if keywords is not None else None,
                **({"measured_seconds": measured_at[i]} if measured_at[i] is not None else {}), **contacts,
                **({"vocabulary": known[i].to_dict()} if known else {})))
    return out


def measured_lengths(model: TextToMotionModel, matches: Sequence[PromptMatch] | None, guidance: float | None,
                     seconds: float | None, count: int) -> tuple[list[int | None], list[float | None]]:
    """Return each prompt's pose-code length (None: END decides) and the seconds it was measured at (None: not).

    A prompt sampled at the guidance measured for its action (none given, no ``seconds``) is made at the length
    that guidance was measured at (:meth:`Vocabulary.measured_seconds`): the END the base Transformer writes under
    a strong guidance was never measured, and "a person dances briefly" at its 16 stopped after 0.2 s (4 frames,
    every seed; an audit)."""
    if seconds is not None or guidance is not None or not matches:
        return [None] * count, [None] * count
    secs = [model.vocabulary.measured_seconds(m.action, m.style) if m.guidance is not None and m.guidance != 1.0
            and m.action is not None else None for m in matches]
    return [None if s is None else check_seconds(model, min(s, model.max_seconds)) for s in secs], secs


def prompt_guidance(model: TextToMotionModel, matches: Sequence[PromptMatch] | None, guidance: float | None,
                    count: int) -> list[float]:
    """Return the base Transformer's guidance for each of ``count`` prompts, checked (:func:`check_guidance`).

    ``guidance`` given: that scale for every prompt. Otherwise a prompt whose match (:func:`vocabulary_matches`)
    carries a guidance measured for its (action, style) on this model (``PromptMatch.guidance``, kept by
    ``bench/bench_probes.py --calibrate``) gets that one, every other prompt the model's default."""
    if guidance is not None or not matches:
        return [check_guidance(model, guidance)] * count
    return [check_guidance(model, m.guidance) for m in matches]


def vocabulary_matches(model: TextToMotionModel, texts: Sequence[str], backend: str = "pgr2m", *,
                       strict: bool = False) -> list[PromptMatch] | None:
    """Match each text to its nearest training captions (None for a model without a vocabulary).

    A text outside the vocabulary, or one this model's motions with ``backend`` were measured to do poorly
    (or, unmeasured, of a rare action), logs a warning. ``strict``: such a text is refused instead — an
    InputError naming every one of them and why — and so is a model without a vocabulary (nothing to check
    against); callers check before making anything.
    """
    if model.vocabulary is None:
        if strict:
            raise InputError("strict vocabulary: this model carries no vocabulary to check the prompts against "
                             "(build one with 'pgr2m vocab build'), or drop the strict option")
        return None
    matches = model.vocabulary.match(list(texts), model.text_encoder, backend=backend, model_hash=model.model_hash)
    warnings = list(dict.fromkeys(m.warning() for m in matches if m.warning()))
    if strict and warnings:
        raise InputError(f"strict vocabulary: refused {len(warnings)} prompt(s) the model does not know or was "
                         f"measured to do poorly with {backend}: " + " | ".join(warnings)
                         + " — reword them ('pgr2m vocab' lists what it knows) or drop the strict option")
    for w in warnings:
        log.warning(w)
    return matches
