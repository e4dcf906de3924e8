"""The text-to-motion model: the parts ``generate`` needs, read from a training run or a model bundle.

A :class:`TextToMotionModel` bundles the tokenizer (pose codes + residual codes, paper Sec. III-B/C), the base
Transformer (pose codes from text, Sec. III-D), the refine Transformer (residual codes, Sec. III-E; absent for a
``train base`` run), the text encoder, the training data's feature normalisation, optionally the CoMo
baseline's own tokenizer and the training vocabulary (:mod:`pgr2m.pipeline.vocabulary`).
:meth:`TextToMotionModel.load` reads a ``train base`` or ``train refine`` run (it records its tokenizer, base
model, text encoder and normalisation) or a bundle folder whose ``model.json`` names those runs
(:data:`BUNDLE_KEYS`); ``"default"`` is the built-in model (:mod:`pgr2m.pipeline.bundle`). Everything read is
checked (:mod:`pgr2m.model.checkpoint`): a damaged file is one :class:`~pgr2m.errors.InputError` naming it.

Precision (:data:`PRECISIONS`): ``"fp32"`` (the default: exact float32 everywhere) or ``"int8"`` (the Linears
of the base and refine Transformers with int8 weights and dynamically quantised inputs,
:mod:`pgr2m.model.int8`; the text encoder and the tokenizer's decoder stay float32).
``TextToMotionModel.load(..., precision="int8")`` or :meth:`TextToMotionModel.with_precision`.

Guidance: a base (refine) Transformer trained with condition dropout can be sampled with classifier-free
guidance; :func:`check_guidance` / :func:`check_refine_guidance` refuse a scale the model cannot use.

Shapes: F features (the tokenizer's feature width).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import BaseTransformer, BaseTransformerConfig
from pgr2m.model.checkpoint import load_checkpoint, model_from_checkpoint, resolve_run
from pgr2m.model.refine_transformer import RefineTransformer, RefineTransformerConfig
from pgr2m.model.text_encoder import ConditionPrefix, TextEncoder, condition_prefix, text_encoder_from_spec
from pgr2m.model.tokenizer import Tokenizer
from pgr2m.pipeline.bundle import resolve_model_arg
from pgr2m.pipeline.vocabulary import Vocabulary
from pgr2m.posecodes import MODEL_STRIDE

__all__ = ["TextToMotionModel", "BACKENDS", "BASE_KIND", "REFINE_KIND", "FPS", "PRECISIONS", "MAX_GUIDANCE",
           "BUNDLE_KEYS", "check_precision", "check_guidance", "check_refine_guidance"]

BACKENDS = ("pgr2m", "como")
BASE_KIND = "base_transformer"
REFINE_KIND = "refine_transformer"
FPS = 20.0  # HumanML3D frame rate: one pose-code frame = 4 frames = 0.2 s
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
