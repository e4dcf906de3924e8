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

A :class:`TextToMotionModel` bundles the parts; :meth:`TextToMotionModel.load` reads a ``train base`` or
``train refine`` run (it records its tokenizer, base model, text encoder and normalisation).

Precision (:data:`PRECISIONS`): ``"fp32"`` (the default: exact float32 everywhere) or ``"int8"`` (the Linears
of the base and refine Transformers with int8 weights and dynamically quantised inputs,
:mod:`pgr2m.model.int8`; the text encoder and the tokenizer's decoder stay float32). ``generate(...,
precision="int8")``, ``TextToMotionModel.load(..., precision="int8")`` or :meth:`TextToMotionModel.with_precision`;
every motion records its ``precision``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import logging
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pgr2m.cleanup import CleanupConfig, cleanup_motion
from pgr2m.data.features import features_to_joints, rigid_bones
from pgr2m.errors import InputError
from pgr2m.geometry.realise import realise
from pgr2m.model.base_transformer import BaseTransformer, BaseTransformerConfig
from pgr2m.model.checkpoint import load_checkpoint, model_from_checkpoint, resolve_run
from pgr2m.model.refine_transformer import RefineTransformer, RefineTransformerConfig
from pgr2m.model.text_encoder import ConditionPrefix, TextEncoder, condition_prefix, text_encoder_from_spec
from pgr2m.model.tokenizer import Tokenizer
from pgr2m.motion import Motion
from pgr2m.pipeline.bundle import resolve_model_arg
from pgr2m.pipeline.threads import ThreadPlan, as_plan, stage_threads
from pgr2m.pipeline.vocabulary import PromptMatch, Vocabulary
from pgr2m.posecodes import MODEL_STRIDE

__all__ = ["TextToMotionModel", "GeneratedCodes", "generate", "generate_codes", "decoded_joints", "vocabulary_matches",
           "BACKENDS", "BASE_KIND", "REFINE_KIND", "FPS", "PRECISIONS", "check_precision", "check_guidance",
           "check_refine_guidance", "prompt_guidance"]

log = logging.getLogger(__name__)

BACKENDS = ("pgr2m", "como")
BASE_KIND = "base_transformer"
REFINE_KIND = "refine_transformer"
FPS = 20.0  # HumanML3D frame rate: one pose-code frame = 4 frames = 0.2 s
DEFAULT_CLEANUP = CleanupConfig(measure=False)  # generate cleans up by default (its report is not kept)
PRECISIONS = ("fp32", "int8")
#: the largest guidance scale taken (the CLI's --guidance range)
MAX_GUIDANCE = 100.0

BUNDLE_KEYS = {"refine", "base", "como_tokenizer", "vocabulary", "guidance", "refine_guidance"}  # model.json


def check_precision(precision: str) -> str:
    """Return ``precision`` if it is one of :data:`PRECISIONS`, else raise an :class:`InputError` naming them."""
    if precision not in PRECISIONS:
        raise InputError(f"precision {precision!r} is unknown; expected one of {list(PRECISIONS)}")
    return precision


def _state_hash(*modules: torch.nn.Module | None) -> str:
    h = hashlib.sha256()
    for m in modules:
        if m is None:
            h.update(b"none")
            continue
        for k, v in sorted(m.state_dict().items()):
            h.update(k.encode())
            h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


@dataclass
class TextToMotionModel:
    """Everything text → joints needs; ``mean``/``std`` (F,) are the training data's feature normalisation."""

    tokenizer: Tokenizer
    base: BaseTransformer
    text_encoder: TextEncoder
    mean: np.ndarray
    std: np.ndarray
    refine: RefineTransformer | None = None
    como_tokenizer: Tokenizer | None = None  # the CoMo baseline's own decoder (S = 0), trained on its own
    fps: float = FPS
    pose_convention: str = "body"   # the pose parser convention the tokenizer was trained with
    model_hash: str = ""
    sources: dict[str, str] = field(default_factory=dict)
    cond_drop: float = 0.0          # the base's condition dropout in training (> 0: it can be guided)
    guidance: float = 1.0           # default guidance scale (a bundle's model.json "guidance"; 1: none)
    refine_cond_drop: float = 0.0   # the refine's condition dropout in training (> 0: it can be guided)
    refine_guidance: float = 1.0    # its default guidance scale (model.json "refine_guidance"; 1: none)
    vocabulary: Vocabulary | None = None  # what it was trained on (a bundle's "vocabulary" part)
    precision: str = "fp32"         # of the base and refine Transformers (PRECISIONS); see with_precision
    _variants: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_precision(self.precision)
        f = self.tokenizer.config.feature_dim
        self.mean = np.asarray(self.mean, dtype=np.float32).reshape(-1)
        self.std = np.asarray(self.std, dtype=np.float32).reshape(-1)
        if self.mean.shape != (f,) or self.std.shape != (f,):
            raise InputError(f"mean/std must have {f} values (the tokenizer's feature width); "
                             f"got {self.mean.shape} and {self.std.shape}")
        if not (np.isfinite(self.mean).all() and np.isfinite(self.std).all() and (self.std > 0).all()):
            bad = int((~np.isfinite(self.mean)).sum() + (~(np.isfinite(self.std) & (self.std > 0))).sum())
            raise InputError(f"the feature mean/std hold {bad} values that are not finite (or a std not above 0); "
                             f"expected the training data's statistics (the model's {self.sources.get('base', 'base')} "
                             "config.json \"extra\")")
        if self.base.config.cond_dim != self.text_encoder.dim:
            raise InputError(f"the base Transformer expects {self.base.config.cond_dim}-d text features but "
                             f"the text encoder gives {self.text_encoder.dim}")
        if self.refine is not None:
            rc, tc = self.refine.config, self.tokenizer.config
            if (rc.num_stages, rc.codebook_size) != (tc.num_stages, tc.codebook_size):
                raise InputError(f"refine Transformer predicts {rc.num_stages}×{rc.codebook_size} codes but "
                                 f"the tokenizer has {tc.num_stages}×{tc.codebook_size}")
        self.tokenizer.eval()
        self.base.eval()
        if self.refine is not None:
            self.refine.eval()
        if not self.model_hash:
            self.model_hash = _state_hash(self.tokenizer, self.base, self.refine)

    def with_precision(self, precision: str | None) -> TextToMotionModel:
        """Return this model with its base and refine Transformers at ``precision`` (None: as they are).

        ``"int8"`` of a float32 model is a copy (made once, then kept: the float32 model stays as it was)
        whose Transformers' Linears hold int8 weights (:func:`pgr2m.model.int8.quantize_int8_`); the
        tokenizers, text encoder, normalisation, vocabulary and ``model_hash`` (the weights it was made from)
        are shared. An int8 model cannot give back float32 weights: load the model again for ``"fp32"``."""
        if precision is None or precision == self.precision:
            return self
        check_precision(precision)
        if self.precision != "fp32":
            raise InputError(f"this model's Transformers are already {self.precision}; load it again "
                             f"(TextToMotionModel.load(..., precision={precision!r})) for {precision}")
        if precision not in self._variants:
            import copy

            from pgr2m.model.int8 import quantize_int8_

            base = quantize_int8_(copy.deepcopy(self.base))
            refine = None if self.refine is None else quantize_int8_(copy.deepcopy(self.refine))
            self._variants[precision] = dataclasses.replace(self, base=base, refine=refine, precision=precision)
        return self._variants[precision]

    def decoder_for(self, backend: str) -> Tokenizer:
        """Return the tokenizer that decodes ``backend``'s codes.

        That is PGR²M's own, or for ``"como"`` the CoMo tokenizer when the model has one (the paper's
        baseline), else PGR²M's decoder on pose codes alone ("Ours (Base)").
        """
        if backend == "como" and self.como_tokenizer is not None:
            return self.como_tokenizer
        return self.tokenizer

    @property
    def max_seconds(self) -> float:
        """The longest motion the base Transformer makes, in seconds."""
        return self.base.config.max_tokens * MODEL_STRIDE / self.fps

    def prefix(self, texts: Sequence[str], keywords: Sequence[Sequence[str]] | None,
               config: BaseTransformerConfig | RefineTransformerConfig) -> ConditionPrefix:
        """Encode ``texts`` (and ``keywords`` if the Transformer uses them) as its prefix (B, L_c, D_text)."""
        return condition_prefix(self.text_encoder, texts, config.cond_len,
                                keywords=keywords if config.use_keywords else None,
                                use_tokens=not config.use_keywords)

    @classmethod
    def load(cls, path: str | os.PathLike | None = "default", map_location: str = "cpu",
             precision: str = "fp32") -> TextToMotionModel:
        """Read a ``train refine`` run, a ``train base`` run (no refine), or a model bundle (:meth:`_load`).

        What the files hold is the user's input: a value of the wrong kind anywhere in them (``"refine": 5`` in
        model.json, a word for a number in a config's ``extra``) is an InputError naming the model, not an
        internal error from the code that reads it (an audit found about twenty)."""
        try:
            return cls._load(path, map_location, precision)
        except InputError:
            raise
        except (TypeError, ValueError, KeyError, IndexError, AttributeError, ZeroDivisionError, OverflowError,
                RuntimeError, OSError) as exc:
            said = str(exc).splitlines()[0][:160] if str(exc) else ""
            raise InputError(f"{path}: cannot read the model ({type(exc).__name__}: {said}); a file of it holds "
                             "a value of the wrong kind — the bundle or one of its parts is damaged") from exc

    @classmethod
    def _load(cls, path: str | os.PathLike | None = "default", map_location: str = "cpu",
              precision: str = "fp32") -> TextToMotionModel:
        """Read a ``train refine`` run, a ``train base`` run (no refine), or a model bundle.

        ``precision`` (:data:`PRECISIONS`): ``"int8"`` quantises the base and refine Transformers as they are
        loaded (:meth:`with_precision`; no float32 copy is kept).

        A refine run brings tokenizer + base + refine; a bundle is a folder with ``model.json`` naming its
        parts relative to itself, ``{"refine": "refine", "como_tokenizer": "tokenizer-como"}``
        (``como_tokenizer`` optional; ``"guidance": G`` sets :attr:`guidance`, the scale generation uses unless
        told otherwise, and ``"refine_guidance": G`` :attr:`refine_guidance`, the refine Transformer's).
        ``"default"`` (or ``None``) is the built-in model, as on the command
        line (:func:`pgr2m.pipeline.bundle.resolve_model_arg`)."""
        check_precision(precision)
        if precision != "fp32":
            return cls.load(path, map_location=map_location).with_precision(precision)
        path = resolve_model_arg(path)
        bundle = Path(path) / "model.json"
        if bundle.exists():
            import json

            try:
                parts = json.loads(bundle.read_text())
                main_part = parts.get("refine") or parts["base"]
            except (json.JSONDecodeError, KeyError, AttributeError) as exc:
                raise InputError(f"{bundle}: expected {{\"refine\" or \"base\": …, \"como_tokenizer\": …}} "
                                 f"({exc})") from None
            unknown = sorted(set(parts) - BUNDLE_KEYS)
            if unknown:
                raise InputError(f"{bundle}: unknown keys {unknown} (expected some of {sorted(BUNDLE_KEYS)})")
            if not isinstance(main_part, str) or (Path(path) / main_part / "model.json").exists():
                # a part that is a bundle again (".": the bundle itself) recursed until Python gave up
                raise InputError(f"{bundle}: \"refine\"/\"base\" is {main_part!r}; expected the folder of a "
                                 "'pgr2m train refine' or 'train base' run, not a model bundle")
            model = cls.load(Path(path) / main_part, map_location=map_location)
            if parts.get("como_tokenizer"):
                como_path = resolve_run(Path(path) / parts["como_tokenizer"])
                ck_como = load_checkpoint(como_path, map_location=map_location)
                model.como_tokenizer = Tokenizer.from_loaded(ck_como, map_location=map_location).eval()
                model.sources["como_tokenizer"] = str(como_path)
                model.model_hash = hashlib.sha256((model.model_hash + ck_como.sha256).encode()).hexdigest()
            if parts.get("vocabulary"):
                model.vocabulary = Vocabulary.load(Path(path) / parts["vocabulary"])
                model.sources["vocabulary"] = str(Path(path) / parts["vocabulary"])
            for key, check in (("guidance", check_guidance), ("refine_guidance", check_refine_guidance)):
                if key not in parts:                      # the bundle's default sampling
                    continue
                g = parts[key]
                if isinstance(g, bool) or not isinstance(g, int | float):
                    raise InputError(f"{bundle}: \"{key}\" must be a number (1: none); got {g!r}")
                setattr(model, key, check(model, g))
                if getattr(model, key) != 1.0:            # other outputs from the same weights: another hash
                    tag = "guidance" if key == "guidance" else "refine guidance"
                    model.model_hash = hashlib.sha256(
                        f"{model.model_hash}|{tag}={getattr(model, key)!r}".encode()).hexdigest()
            return model
        folder = resolve_run(path)
        ck = load_checkpoint(folder, map_location=map_location)
        refine = None
        sources = {}
        if ck.kind == REFINE_KIND:
            refine = model_from_checkpoint(ck, RefineTransformer, RefineTransformerConfig)
            sources["refine"] = str(folder)
            base_path = _recorded_path(ck.extra, "base", folder)
            ck_base = load_checkpoint(resolve_run(base_path), kind=BASE_KIND, map_location=map_location)
        elif ck.kind == BASE_KIND:
            ck_base = ck
        else:
            raise InputError(f"{folder}: a {ck.kind!r} checkpoint; expected a base or refine Transformer run")
        base = model_from_checkpoint(ck_base, BaseTransformer, BaseTransformerConfig)
        sources["base"] = str(ck_base.folder)
        tok_path = resolve_run(_recorded_path(ck_base.extra, "tokenizer", ck_base.folder))
        ck_tok = load_checkpoint(tok_path, map_location=map_location)
        tokenizer = Tokenizer.from_loaded(ck_tok, map_location=map_location)
        sources["tokenizer"] = str(tok_path)
        extra = ck_base.extra
        for key in ("text_encoder", "mean", "std"):
            if key not in extra:
                raise InputError(f"{ck_base.folder}: checkpoint lacks {key!r}; "
                                 "was it written by 'pgr2m train base'?")
        parts = [ck_tok, ck_base] + ([ck] if refine is not None else [])   # each file's digest as checked
        digest = hashlib.sha256("|".join(p.sha256 for p in parts).encode()).hexdigest()
        return cls(tokenizer=tokenizer, base=base, refine=refine, text_encoder=text_encoder_from_spec(
            extra["text_encoder"]), mean=np.asarray(extra["mean"]), std=np.asarray(extra["std"]),
            fps=float(extra.get("fps", FPS)), pose_convention=str(extra.get("pose_convention", "body")),
            model_hash=digest, sources=sources, cond_drop=float(extra.get("cond_drop", 0.0)),
            refine_cond_drop=float(ck.extra.get("cond_drop", 0.0)) if refine is not None else 0.0)


def _recorded_path(extra: dict, key: str, folder: Path) -> Path:
    """Find a component a checkpoint records: first relative to the run (runs moved together), then as is."""
    if key not in extra:
        raise InputError(f"{folder}: checkpoint does not record its {key!r} (expected a pgr2m training run)")
    rel = extra.get(f"{key}_relative")
    if rel and (folder.parent / rel).exists():        # folder = RUN/best or RUN/last; rel is relative to RUN
        return (folder.parent / rel).resolve()
    p = Path(extra[key])
    if p.exists():
        return p
    raise InputError(f"{folder}: its {key} {p} no longer exists; keep runs together (or retrain)")


@dataclass(frozen=True)
class GeneratedCodes:
    """Codes of one batch: pose (B, T′, 392) bool, residual (B, S, T′) int64 or None, lengths (B,) int64."""

    pose: torch.Tensor
    residual: torch.Tensor | None
    lengths: torch.Tensor


def _generators(seeds: Sequence[int], stream: int) -> list[torch.Generator]:
    # stream 0 = base, 1 = refine: independent draws from one user seed
    return [torch.Generator().manual_seed((int(s) * 2 + stream) % (2**63)) for s in seeds]


def _checked_scale(scale: float, cond_drop: float, name: str, part: str) -> float:
    """``scale`` as a float, refused when not a positive number or ≠ 1 for a ``part`` trained without dropout."""
    scale = float(scale)
    if not (math.isfinite(scale) and 0 < scale <= MAX_GUIDANCE):      # 1e308 was taken (a model.json, an audit)
        raise InputError(f"{name} must be a positive number up to {MAX_GUIDANCE:g} (1: none); got {scale}")
    if scale != 1.0 and cond_drop <= 0:
        raise InputError(f"this model's {part} Transformer was trained without condition dropout, so it has no "
                         f"text-free prediction to guide with; use {name} 1 (or train one with 'pgr2m train "
                         f"{part} --cond-drop 0.1')")
    return scale


def check_guidance(model: TextToMotionModel, guidance: float | None) -> float:
    """Return the scale to sample with (None: the model's default, :attr:`TextToMotionModel.guidance`).

    Refuses a scale the model cannot use: ≤ 0, not finite, or ≠ 1 with an unguidable base (a base trained
    without condition dropout has no text-free prediction to guide with)."""
    return _checked_scale(model.guidance if guidance is None else guidance, model.cond_drop, "guidance", "base")


def check_refine_guidance(model: TextToMotionModel, guidance: float | None) -> float:
    """Return the refine Transformer's scale to sample with (None: :attr:`TextToMotionModel.refine_guidance`).

    Refuses a scale that is not a positive number, and one ≠ 1 for a refine trained without condition dropout."""
    return _checked_scale(model.refine_guidance if guidance is None else guidance, model.refine_cond_drop,
                          "refine guidance", "refine")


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
    plan = as_plan(threads)
    feats = decode_features(model, pose, residual, backend, plan, timings)
    with stage_threads(plan, "joints", timings=timings):
        return cleaned_joints(model, decoded_joints(feats), feats, cleanup)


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
             cleanup: CleanupConfig | None = DEFAULT_CLEANUP, precision: str | None = None,
             refine_guidance: float | None = None, strict_vocabulary: bool = False) -> list[Motion]:
    """Generate ``n`` motions per text (text-major order).

    ``seconds`` fixes the length (rounded to whole 0.2 s pose-code frames); otherwise END decides. Sampling
    is per-category softmax at ``temperature`` (the reference's test setting) unless ``greedy``;
    ``guidance``, ``refine_guidance``, ``threads`` and ``timings`` see :func:`generate_codes`; with ``guidance``
    left out, a prompt of an (action, style) whose guidance was measured on this model samples with that one
    (:func:`prompt_guidance`), recorded in its metadata. ``model`` is a
    loaded model, a path, or ``"default"`` (the built-in model, also when left out). ``cleanup`` (on by default;
    None: off) plants the feet on a floor and removes jitter (:mod:`pgr2m.cleanup`). ``precision``: ``"fp32"``
    (exact; the default of a model loaded without one) or ``"int8"`` (:data:`PRECISIONS`; None: the model's
    own), recorded in each motion's metadata. ``strict_vocabulary``: refuse, before generating, any text the
    model does not know or was measured to do poorly (:func:`vocabulary_matches`); otherwise each is warned
    about and recorded in its motion's metadata."""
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
    jobs = [(i, k) for i in range(len(texts)) for k in range(n)]
    chunks = []                      # batches of one guidance each (consecutive texts of one scale share them)
    for _, same in itertools.groupby(jobs, key=lambda j: scales[j[0]]):
        same = list(same)
        chunks += [same[start: start + batch_size] for start in range(0, len(same), batch_size)]
    out: list[Motion] = []
    for chunk in chunks:
        codes = generate_codes(model, [texts[i] for i, _ in chunk], [seed + k for _, k in chunk],
                               backend=backend, tokens=tokens, greedy=greedy, temperature=temperature,
                               keywords=None if keywords is None else [keywords[i] for i, _ in chunk],
                               use_cache=use_cache, guidance=scales[chunk[0][0]], threads=threads, timings=timings,
                               refine_guidance=refine_guidance)
        for row, (i, k) in enumerate(chunk):
            tl = int(codes.lengths[row])
            res = None if codes.residual is None else codes.residual[row, :, :tl]
            joints = decode_codes(model, codes.pose[row, :tl], res, backend, threads, timings, cleanup=cleanup)
            decoder = ("como-tokenizer" if model.decoder_for(backend) is not model.tokenizer else
                       "pgr2m-tokenizer" + (" (pose codes only)" if res is None else ""))
            out.append(Motion.from_joints(
                joints, fps=model.fps, text=texts[i], seed=seed + k, backend=backend, decoder=decoder,
                model_hash=model.model_hash, tokens=tl, greedy=bool(greedy), temperature=float(temperature),
                guidance=scales[i], cleanup=cleanup is not None, precision=model.precision,
                **({"refine_guidance": float(refine_guidance)} if refine_guidance != 1.0 else {}),
                requested_seconds=seconds, keywords=list(keywords[i]) if keywords is not None else None,
                **({"vocabulary": known[i].to_dict()} if known else {})))
    return out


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
