"""What a model was trained on, and how close a prompt is to it.

A text-to-motion model only knows the motions its training captions describe; a prompt far from all of them
still yields a motion (the nearest thing the base Transformer can write), which looks like an answer but is not
one. A :class:`Vocabulary` is the compact record a model bundle carries of its training text: the distinct
training captions, their sentence embeddings from the model's own text encoder (N, D_text) float16, unit
length, and, where the captions come from labelled mocap (Bandai Namco: action × style), the labels and clip
counts. :meth:`Vocabulary.match` gives each prompt its nearest training captions with cosine similarities and
says whether the prompt is inside the model's vocabulary: ``similarity ≥ threshold``, a threshold calibrated
(:func:`pgr2m.pipeline.vocab_build.calibrate`) on held-back captions and in-domain paraphrases against
out-of-domain prompts.

Files (a folder, normally the bundle's): ``vocab.safetensors`` (``embeddings`` (N, D_text) float16) and
``vocab.json`` (captions, labels, counts, threshold, calibration table, the encoder's spec, provenance).
Building one from a training split and calibrating its threshold is :mod:`pgr2m.pipeline.vocab_build`.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pgr2m.data.captions import caption_label
from pgr2m.errors import InputError
from pgr2m.files import atomic_path, write_text_atomic
from pgr2m.model.text_encoder import TextEncoder

__all__ = ["Vocabulary", "PromptMatch", "MeasuredCheck", "CalibrationRow", "caption_label", "embed_sentences",
           "RARE_CLIPS", "MEASURED_PASS_SHARE", "VOCAB_FILE", "VOCAB_JSON"]

log = logging.getLogger(__name__)

# An action with fewer training clips than this is "rare": known words, little to learn from — the rule for a
# prompt whose (action, style) has no measured check (below). Set with bench/bench_probes.py on an earlier
# built-in model, where walk backward (16 clips), to the left / right (21) and waves goodbye (22) failed every seed
# with both backends and bow (28) passed every seed. Later models learned several of them (the built-in one walks
# backward and to the right and waves goodbye in ≥ 19 of 20 seeds), so a bundle carries its own measurements and
# they take precedence; for an action nobody measured the count stays the cautious guess.
RARE_CLIPS = 25
RARE_STYLE_SHARE = 0.05   # ... and an action's style with fewer clips than that and under 5 % of the action's
# A measured (action, style) is rare when its motions pass their check in fewer than this share of the seeds: the
# probe suite's bar, 4 of 5 seeds.
MEASURED_PASS_SHARE = 0.8
VOCAB_FILE = "vocab.safetensors"
VOCAB_FORMAT = "pgr2m-vocabulary/1"
VOCAB_JSON = "vocab.json"
_BATCH = 64

@torch.no_grad()
def embed_sentences(encoder: TextEncoder, texts: list[str]) -> np.ndarray:
    """Embed sentences as unit vectors (N, D_text) float32 with the model's text encoder."""
    rows = []
    for start in range(0, len(texts), _BATCH):
        s = encoder.encode(texts[start: start + _BATCH]).sentence                 # (B, D_text)
        rows.append(torch.nn.functional.normalize(s.float(), dim=-1).numpy())
    return np.concatenate(rows) if rows else np.zeros((0, encoder.dim), np.float32)


#: a prompt of one side (left or right) takes the nearest caption not of the other side within this cosine of the
#: nearest (among the nearest SIDE_SEARCH)
SIDE_MARGIN = 0.05
SIDE_SEARCH = 50


def _sides(text: str) -> set[str]:
    """Return the sides ("left", "right") a text names as words."""
    return {w for w in ("left", "right") if re.search(rf"\b{w}\b", text.lower())}


#: the length (s) of the probes that measure and calibrate a model (bench/bench_probes.py --seconds), where a
#: vocabulary's record does not say
GUIDED_SECONDS = 4.0


@dataclass(frozen=True)
class MeasuredCheck:
    """How often a model's motions for one labelled prompt did what it asks (``bench/bench_probes.py --record``).

    ``check`` is the kinematic rule (e.g. "leftward > 0.2 m/s"), ``passed`` of ``seeds`` motions passed it;
    ``guidance`` the base Transformer's guidance they were sampled with where it was the (action, style)'s own
    measured guidance (:meth:`Vocabulary.record_guidance`), None where it was the model's default."""

    prompt: str
    check: str
    passed: int
    seeds: int
    guidance: float | None = None

    @property
    def poor(self) -> bool:
        """Whether fewer than :data:`MEASURED_PASS_SHARE` of the seeds passed."""
        return self.passed < MEASURED_PASS_SHARE * self.seeds

    def to_dict(self) -> dict[str, Any]:
        """Return the check as a JSON-ready dict (``guidance`` only where it is set)."""
        return {k: v for k, v in asdict(self).items() if k != "guidance" or v is not None}


@dataclass(frozen=True)
class PromptMatch:
    """One prompt against the vocabulary.

    ``nearest`` = [(caption, cosine)], best first; ``known`` = similarity ≥ threshold; ``action``/``style``
    of the best caption where labelled, with its training clips; ``measured`` what the vocabulary recorded of
    this model's motions for that (action, style) with the backend asked for, if anything; ``guidance`` the
    base Transformer's guidance measured for that (action, style) on this model (:meth:`Vocabulary.record_guidance`),
    which generation uses for a known prompt unless told another, else None."""

    text: str
    similarity: float
    threshold: float
    known: bool
    nearest: tuple[tuple[str, float], ...]
    action: str | None = None
    style: str | None = None
    action_clips: int = 0
    style_clips: int = 0              # training clips of the best caption's action in its style
    measured: MeasuredCheck | None = None
    action_passed: bool = False       # the action was measured in another style and passed there
    guidance: float | None = None

    @property
    def rare(self) -> bool:
        """Whether the prompt is known but one the model does poorly.

        Where its nearest caption's (action, style) was measured (:attr:`measured`), whether fewer than
        :data:`MEASURED_PASS_SHARE` of the measured motions passed their check; otherwise whether the action had
        fewer than :data:`RARE_CLIPS` training clips (unless it passed in a style measured at the guidance this
        prompt samples at), or the
        action in that style fewer than that and under :data:`RARE_STYLE_SHARE` of the action's.
        """
        if not self.known or self.action is None:
            return False
        if self.measured is not None:
            return self.measured.poor
        return (self.action_clips < RARE_CLIPS and not self.action_passed) or self._rare_style

    @property
    def _rare_style(self) -> bool:
        return self.style_clips < RARE_CLIPS and self.style_clips < RARE_STYLE_SHARE * self.action_clips

    def to_dict(self) -> dict[str, Any]:
        """Return the match as a JSON-ready dict."""
        return {"similarity": round(self.similarity, 4), "threshold": round(self.threshold, 4),
                "known": self.known, "rare": self.rare, "nearest": [[c, round(s, 4)] for c, s in self.nearest],
                "action": self.action, "style": self.style, "action_clips": self.action_clips,
                "style_clips": self.style_clips, "action_passed": self.action_passed,
                "measured": self.measured.to_dict() if self.measured is not None else None,
                **({"guidance": self.guidance} if self.guidance is not None else {})}

    def warning(self) -> str | None:
        """Warn in one line for a prompt outside the vocabulary or of a rare action; None otherwise."""
        if self.rare and self.measured is not None:
            m = self.measured
            at = f" at guidance {m.guidance:g}" if m.guidance is not None else ""
            return (f"prompt {self.text!r} is nearest to {self.nearest[0][0]!r} (similarity {self.similarity:.2f}); "
                    f"measured on this model, its motions for {m.prompt!r}{at} passed the check '{m.check}' in only "
                    f"{m.passed} of {m.seeds} seeds: expect a motion that may not do what was asked")
        if self.rare:
            return (f"prompt {self.text!r} is nearest to {self.nearest[0][0]!r} (similarity {self.similarity:.2f}), "
                    f"{'an action in a style' if self._rare_style else 'an action'} the model saw in only "
                    f"{self.style_clips if self._rare_style else self.action_clips} training clip(s): expect a "
                    "poor motion")
        if self.known:
            return None
        return (f"prompt {self.text!r} is outside what the model was trained on: nearest training caption "
                f"{self.nearest[0][0]!r} (similarity {self.similarity:.2f} < {self.threshold:.2f}); the motion "
                "will be the nearest thing the model knows, not what was asked ('pgr2m vocab' lists what it knows)")


@dataclass(frozen=True)
class CalibrationRow:
    """Similarity of one group of prompts to the vocabulary.

    Its size, min / median / max, and how many the threshold calls known.
    """

    group: str
    count: int
    minimum: float
    median: float
    maximum: float
    known: int


@dataclass
class Vocabulary:
    """Distinct training captions with unit embeddings (N, D_text) and their labels; see the module doc."""

    captions: list[str]
    embeddings: np.ndarray
    encoder_spec: dict[str, Any]
    threshold: float = 0.0
    labels: list[tuple[str, str] | None] = field(default_factory=list)
    action_clips: dict[str, int] = field(default_factory=dict)
    pair_clips: dict[str, int] = field(default_factory=dict)        # "action|style" → training clips
    calibration: list[CalibrationRow] = field(default_factory=list)
    source: dict[str, Any] = field(default_factory=dict)
    # measured checks of one model's motions: {"model_hash", "source", "backends": {backend: {"action|style":
    # MeasuredCheck fields}}} (record_checks), and "guidance": {"action|style": G} (record_guidance); used only
    # for that model
    measured: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.embeddings = np.asarray(self.embeddings)
        if self.embeddings.ndim != 2 or self.embeddings.shape[0] != len(self.captions):
            raise InputError(f"vocabulary: {len(self.captions)} captions but embeddings of shape "
                             f"{self.embeddings.shape}; expected (N, D_text)")
        if not self.labels:
            self.labels = [caption_label(c) for c in self.captions]

    # ------------------------------------------------------------------------------------------- queries
    def match(self, texts: list[str], encoder: TextEncoder, k: int = 3, *, backend: str | None = None,
              model_hash: str | None = None) -> list[PromptMatch]:
        """Each text's ``k`` nearest training captions (cosine of the encoder's sentence embeddings).

        With ``backend`` and ``model_hash``: each match carries what :meth:`record_checks` measured of that
        model's motions for its nearest caption's (action, style) with that backend, if anything."""
        if encoder.spec.get("backend") != self.encoder_spec.get("backend") or encoder.dim != self.dim:
            raise InputError(f"the vocabulary was embedded with {self.encoder_spec} ({self.dim}-d) but the model's "
                             f"text encoder is {encoder.spec} ({encoder.dim}-d); rebuild it with 'pgr2m vocab build'")
        q = embed_sentences(encoder, list(texts))                                           # (B, D_text)
        sims = q @ self.embeddings.astype(np.float32).T                            # (B, N)
        out = []
        for text, row in zip(texts, sims, strict=True):
            order = np.argsort(-row, kind="stable")
            best = self._same_side(text, row, order)
            top = [best, *(int(i) for i in order[:k] if int(i) != best)][:k]
            lab = self.labels[best]
            known = bool(row[best] >= self.threshold)
            guidance = self.measured_guidance(model_hash, *lab) if lab and known else None
            out.append(PromptMatch(text, float(row[best]), self.threshold, known,
                                   tuple((self.captions[i], float(row[i])) for i in top),
                                   lab[0] if lab else None, lab[1] if lab else None,
                                   self.action_clips.get(lab[0], 0) if lab else 0,
                                   self.pair_clips.get(f"{lab[0]}|{lab[1]}", 0) if lab else 0,
                                   self.measured_check(model_hash, backend, *lab) if lab else None,
                                   bool(lab) and self._action_passed(model_hash, backend, lab[0], guidance),
                                   guidance))
        return out

    def _sides_of(self, i: int) -> set[str]:
        """Return the sides (left, right) training caption ``i`` and its action's name speak of."""
        lab = self.labels[i]
        return _sides(self.captions[i]) | (_sides(lab[0].replace("-", " ")) if lab else set())

    def _same_side(self, text: str, row: np.ndarray, order: np.ndarray) -> int:
        """Return the nearest caption (index) that does not speak of the other side than ``text`` does.

        The sentence encoder hardly tells left from right: "a person greets with the right hand" was nearest a
        caption of raise-up-left-hand (0.697 against 0.691 for the right hand), and its measured check, of the
        left wrist, was reported for it (an audit). A prompt of one side takes the nearest caption of that side
        or of none within :data:`SIDE_MARGIN` of the nearest; otherwise (or for no side, or both) the nearest."""
        best = int(order[0])
        want = _sides(text)
        if len(want) != 1 or not (self._sides_of(best) - want):
            return best
        for i in order[:SIDE_SEARCH]:
            i = int(i)
            if row[i] < row[best] - SIDE_MARGIN:
                break
            if not (self._sides_of(i) - want):
                return i
        return best

    def _measured_rows(self, model_hash: str | None, backend: str | None) -> dict[str, dict[str, Any]]:
        """Return the rows measured of model ``model_hash`` with ``backend`` ("action|style" → fields), else {}."""
        if not model_hash or backend is None or self.measured.get("model_hash") != model_hash:
            return {}
        return self.measured.get("backends", {}).get(backend, {})

    def _action_passed(self, model_hash: str | None, backend: str | None, action: str,
                       guidance: float | None) -> bool:
        """Whether some style of ``action`` was measured, and none was poor, at the prompt's ``guidance``.

        Measured for this model and backend at ``guidance`` (None: the model's default), the scale the prompt
        samples at. A style measured at its own guidance speaks for that scale only: another style of the action
        samples at the default, where the measured one may have failed (the built-in model's guide: 4 of 20 at
        1.5)."""
        rows = [r for r in self.action_checks(model_hash, backend, action).values() if r.guidance == guidance]
        return bool(rows) and not any(r.poor for r in rows)

    def measured_check(self, model_hash: str | None, backend: str | None, action: str,
                       style: str) -> MeasuredCheck | None:
        """Return what was measured of model ``model_hash``'s motions for (action, style) with ``backend``."""
        row = self._measured_rows(model_hash, backend).get(f"{action}|{style}")
        return MeasuredCheck(**row) if row else None

    def guidance_table(self, model_hash: str | None) -> dict[str, float]:
        """Return the base guidance measured per "action|style" on model ``model_hash`` (:meth:`record_guidance`)."""
        if not model_hash or self.measured.get("model_hash") != model_hash:
            return {}
        return {k: float(g) for k, g in self.measured.get("guidance", {}).items()}

    def measured_seconds(self, action: str, style: str) -> float:
        """Return the length (s) the motions of (action, style) were measured at (the probes' 4 s by default)."""
        for rows in self.measured.get("source", {}).values():
            sec = rows.get(f"{action}|{style}", {}).get("seconds")
            if sec is not None and _is_scale(sec):
                return float(sec)
        return GUIDED_SECONDS

    def measured_guidance(self, model_hash: str | None, action: str, style: str) -> float | None:
        """Return the base guidance measured for (action, style) on model ``model_hash`` (any backend), else None."""
        return self.guidance_table(model_hash).get(f"{action}|{style}")

    def action_checks(self, model_hash: str | None, backend: str | None,
                      action: str) -> dict[str, MeasuredCheck]:
        """Return what was measured of model ``model_hash``'s motions for ``action`` with ``backend``, by style."""
        return {k.split("|", 1)[1]: MeasuredCheck(**r) for k, r in self._measured_rows(model_hash, backend).items()
                if k.split("|", 1)[0] == action}

    def record_checks(self, model_hash: str, backend: str, checks: dict[tuple[str, str], MeasuredCheck],
                      source: dict[str, Any]) -> None:
        """Keep measured checks of model ``model_hash``'s motions with ``backend``, by (action, style).

        They replace that backend's earlier ones of the same (action, style), the others stay; measurements of
        another model are dropped. ``source`` (how they were measured) is kept per backend and (action, style)."""
        if not model_hash:
            raise InputError("record_checks needs the hash of the model that was measured")
        if self.measured.get("model_hash") != model_hash:
            self.measured = {"model_hash": model_hash, "source": {}, "backends": {}}
        rows = self.measured["backends"].setdefault(backend, {})
        sources = self.measured["source"].setdefault(backend, {})
        for (a, s), c in sorted(checks.items()):
            rows[f"{a}|{s}"] = c.to_dict()
            sources[f"{a}|{s}"] = dict(source)
        self.measured["backends"][backend] = dict(sorted(rows.items()))
        self.measured["source"][backend] = dict(sorted(sources.items()))

    def record_guidance(self, model_hash: str, guidance: dict[tuple[str, str], float | None]) -> None:
        """Keep the base Transformer's guidance measured for each (action, style) of model ``model_hash``.

        One scale per (action, style), for every backend (their pose codes come from the same base); None drops
        one. Measurements of another model are dropped first, as :meth:`record_checks` does."""
        if not model_hash:
            raise InputError("record_guidance needs the hash of the model that was measured")
        if self.measured.get("model_hash") != model_hash:
            self.measured = {"model_hash": model_hash, "source": {}, "backends": {}}
        table = dict(self.measured.get("guidance", {}))
        for (a, s), g in guidance.items():
            if g is None:
                table.pop(f"{a}|{s}", None)
            elif not _is_scale(g):
                raise InputError(f"guidance for {a}|{s} must be a positive number; got {g}")
            else:
                table[f"{a}|{s}"] = float(g)
        if table:
            self.measured["guidance"] = dict(sorted(table.items()))
        else:
            self.measured.pop("guidance", None)

    @property
    def dim(self) -> int:
        """Width D_text of the embeddings."""
        return int(self.embeddings.shape[1])

    def actions(self) -> dict[str, list[str]]:
        """Map each action to the styles it was trained with (labelled captions only), by training clips."""
        styles: dict[str, set[str]] = {}
        for key in self.pair_clips:
            a, s = key.split("|")
            styles.setdefault(a, set()).add(s)
        order = sorted(styles, key=lambda a: (-self.action_clips.get(a, 0), a))
        return {a: sorted(styles[a]) for a in order}

    def examples(self, action: str, count: int = 2) -> list[str]:
        """Return training captions of an action, the plainest first.

        Those of its style with the most clips first ("normal" on a tie: a style with few is flagged rare), then
        the shortest wording."""
        caps = sorted(((c, lab) for c, lab in zip(self.captions, self.labels, strict=True)
                       if lab and lab[0] == action),
                      key=lambda x: (-self.pair_clips.get(f"{x[1][0]}|{x[1][1]}", 0), x[1][1] != "normal",
                                     len(x[0]), x[0]))
        return [c for c, _ in caps[:count]]

    # ------------------------------------------------------------------------------------------- files
    def save(self, folder: str | os.PathLike) -> Path:
        """Write the vocabulary into ``folder``: embeddings as safetensors, the rest as JSON, atomically."""
        from safetensors.numpy import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / VOCAB_FILE) as tmp:
            save_file({"embeddings": np.ascontiguousarray(self.embeddings.astype(np.float16))}, str(tmp))
        meta = {"format": VOCAB_FORMAT, "encoder": self.encoder_spec, "threshold": self.threshold,
                "captions": self.captions, "labels": [list(x) if x else None for x in self.labels],
                "action_clips": self.action_clips, "pair_clips": self.pair_clips,
                "calibration": [asdict(r) for r in self.calibration], "source": self.source,
                **({"measured": self.measured} if self.measured else {})}
        write_text_atomic(folder / VOCAB_JSON, json.dumps(meta, indent=0, ensure_ascii=False) + "\n")
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Vocabulary:
        """Read a vocabulary written by :meth:`save`; an InputError names what is missing or malformed."""
        from safetensors.numpy import load_file

        folder = Path(folder)
        meta_path, emb_path = folder / VOCAB_JSON, folder / VOCAB_FILE
        if not meta_path.is_file() or not emb_path.is_file():
            raise InputError(f"{folder}: no vocabulary (expected {VOCAB_JSON} and {VOCAB_FILE}; "
                             "'pgr2m vocab build' writes them)")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            if meta.get("format", VOCAB_FORMAT) != VOCAB_FORMAT:
                raise InputError(f"{meta_path}: vocabulary format {meta.get('format')!r}, and this pgr2m reads "
                                 f"{VOCAB_FORMAT!r} (a newer pgr2m wrote it, or it is not a vocabulary)")
            emb = load_file(str(emb_path))["embeddings"]
            threshold = float(meta["threshold"])
            if not (np.isfinite(threshold) and -1.0 <= threshold <= 1.0):
                raise ValueError(f"threshold {threshold} is not a cosine similarity")
            if emb.ndim != 2 or emb.shape[0] != len(meta["captions"]):
                raise ValueError(f"embeddings of shape {emb.shape} for {len(meta['captions'])} captions")
            if not np.issubdtype(emb.dtype, np.floating) or not np.isfinite(emb).all():
                raise ValueError(f"embeddings of dtype {emb.dtype} with NaN or infinite values, or not floats")
            if not isinstance(meta["captions"], list) or not all(isinstance(c, str) for c in meta["captions"]):
                raise ValueError("captions must be a list of texts")
            if not isinstance(meta.get("labels", []), list) or len(meta.get("labels", [])) != len(meta["captions"]):
                raise ValueError(f"{len(meta.get('labels', []))} labels for {len(meta['captions'])} captions")
            for key in ("action_clips", "pair_clips"):
                v = meta.get(key, {})
                if not isinstance(v, dict) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
                                                      for n in v.values()):
                    raise ValueError(f"{key} must map names to clip counts")
            return cls(list(meta["captions"]), emb, dict(meta["encoder"]), threshold,
                       [tuple(x) if x else None for x in meta["labels"]], dict(meta.get("action_clips", {})),
                       dict(meta.get("pair_clips", {})),
                       [CalibrationRow(**r) for r in meta.get("calibration", [])], dict(meta.get("source", {})),
                       _checked_measured(meta.get("measured", {}), folder))
        except InputError:
            raise
        except Exception as exc:       # a damaged file of any kind (safetensors raises its own error type)
            raise InputError(f"{folder}: malformed vocabulary ({str(exc)[:120]}); rebuild it with 'pgr2m vocab "
                             "build'") from None


def _is_scale(g: Any) -> bool:
    """Return whether ``g`` is a guidance scale as kept: a finite number > 0."""
    try:
        return bool(np.isfinite(float(g)) and float(g) > 0)
    except (TypeError, ValueError):
        return False


def _checked_measured(measured: Any, folder: Path) -> dict[str, Any]:
    """Return a vocabulary file's measured checks, every row checked; an InputError names a malformed one."""
    if not measured:
        return {}
    try:
        for backend, rows in measured["backends"].items():
            for key, row in rows.items():
                c = MeasuredCheck(**row)
                if "|" not in key or not (0 <= int(c.passed) <= int(c.seeds)) or int(c.seeds) < 1 or \
                        (c.guidance is not None and not _is_scale(c.guidance)):
                    raise ValueError(f"{backend} {key}: {row}")
        for key, g in measured.get("guidance", {}).items():
            if "|" not in key or not _is_scale(g):
                raise ValueError(f"guidance {key}: {g}")
        str(measured["model_hash"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{folder}: malformed measured checks in {VOCAB_JSON} ({exc}); expected "
                         "{'model_hash', 'backends': {backend: {'action|style': {prompt, check, passed, "
                         "seeds[, guidance]}}}[, 'guidance': {'action|style': G > 0}]} as bench/bench_probes.py "
                         "--record writes them") from None
    return dict(measured)
