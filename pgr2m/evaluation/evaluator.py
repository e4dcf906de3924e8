"""The text–motion matching evaluator of Guo et al. (CVPR 2022), the embedding space of every generation metric.

Three encoders (official code) map a text and a motion into one D-wide space where matched pairs lie close:

* :class:`MovementEncoder` — motion features without the 4 foot-contact dims (B, T, F−4) → two stride-2 convs
  (k4, p1; dropout 0.2, LeakyReLU 0.2) and a linear layer → (B, T/4, D_mov);
* :class:`MotionGRUEncoder` — linear, bidirectional GRU with a learned initial state over the first T/4 steps,
  the last forward and backward states → MLP (Linear, LayerNorm, LeakyReLU 0.2, Linear) → (B, D);
* :class:`TextGRUEncoder` — per-token word vectors (+ a linear embedding of the POS one-hot) → the same
  GRU + MLP → (B, D).

Here the text side reads the **default text encoder's per-token features** (all-MiniLM-L6-v2, 384-d, no POS),
since GloVe is not available offline; users with Guo's bundle load ``finest.tar`` (Comp_v6_KLD005) and GloVe
through :mod:`pgr2m.interop.official_evaluator` (GloVe-300 + 15-way POS, official code token rules).

Padding never changes an embedding (``mask_padding``): frames past a motion's length are zeroed before each
convolution, so a padded motion and the same motion alone embed identically; the GRUs run packed. The official
evaluator did not mask between its convolutions; its loader sets ``mask_padding=False`` and pads to 196 frames,
as the reference does.

Training (:mod:`pgr2m.training.evaluator`, on :mod:`pgr2m.training.loop`'s loop) uses Guo et al.'s contrastive loss
(:func:`matching_loss`): matched pairs pulled together (d²), each text and the motion of another sample of the
batch pushed past a margin (max(0, m − d)²), m = 10. Guo et al. pre-train the movement encoder as a
reconstruction autoencoder and freeze it; here all three encoders train jointly from scratch with the matching
loss alone — one stage, one loss, and on our small caption vocabulary the joint run reaches a useful space in
minutes on a CPU (bench/bench_evaluator.py); the autoencoder stage is not implemented.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from pgr2m.errors import InputError

__all__ = [
    "EvaluatorConfig", "EVALUATOR_CONFIGS", "evaluator_config", "with_text_dims", "CHECKPOINT_KIND",
    "MovementEncoder", "MotionGRUEncoder", "TextGRUEncoder", "TextMotionEvaluator", "MatchingLoss",
    "matching_loss", "WordInputs", "TokenFeatureText", "Evaluator",
]

log = logging.getLogger(__name__)

CHECKPOINT_KIND = "t2m_evaluator"


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes of the evaluator. Defaults: Guo et al.'s Comp_v6_KLD005 (official code, [belief] 512/1024 sizes)."""

    feature_dim: int = 263  # F: HumanML3D features (KIT 251)
    contact_dims: int = 4  # the foot-contact dims dropped from the movement input (259-d for t2m)
    movement_hidden: int = 512  # dim_movement_enc_hidden
    movement_latent: int = 512  # dim_movement_latent
    motion_hidden: int = 1024  # dim_motion_hidden (bi-GRU per direction)
    text_hidden: int = 512  # dim_text_hidden (bi-GRU per direction)
    embed_dim: int = 512  # dim_coemb_hidden: the shared space D
    word_dim: int = 300  # GloVe-300 (the default MiniLM token features: 384)
    pos_dim: int = 15  # POS one-hot (15 tags); 0 = no POS input
    unit: int = 4  # unit_length: the movement encoder's time reduction
    dropout: float = 0.2  # movement-encoder dropout
    mask_padding: bool = True  # zero frames past the length before each conv (False: the reference)
    margin: float = 10.0  # contrastive margin for mismatched pairs ([belief] Guo et al.'s negative_margin 10)

    def __post_init__(self) -> None:
        if self.feature_dim <= self.contact_dims:
            raise InputError(f"feature_dim {self.feature_dim} must exceed contact_dims {self.contact_dims}")
        if min(self.movement_hidden, self.movement_latent, self.motion_hidden, self.text_hidden,
               self.embed_dim, self.word_dim) < 1 or self.pos_dim < 0:
            raise InputError(f"evaluator sizes must be positive: {self}")
        if self.unit != 4:
            raise InputError(f"the movement encoder reduces time by 4 (two stride-2 convs); unit {self.unit}")


#: ``paper``: the reference sizes; ``small``: trained here on the CPU (bench/bench_evaluator.py);
#: ``tiny``: tests. Word width and POS are set from the text front end at training time.
EVALUATOR_CONFIGS: dict[str, EvaluatorConfig] = {
    "paper": EvaluatorConfig(),
    "small": EvaluatorConfig(movement_hidden=256, movement_latent=256, motion_hidden=512, text_hidden=256,
                             embed_dim=256),
    "tiny": EvaluatorConfig(movement_hidden=16, movement_latent=16, motion_hidden=24, text_hidden=16,
                            embed_dim=16),
}


def evaluator_config(name: str) -> EvaluatorConfig:
    """Return the named evaluator config; an InputError lists the known names."""
    if name not in EVALUATOR_CONFIGS:
        raise InputError(f"unknown evaluator config {name!r}; expected one of {sorted(EVALUATOR_CONFIGS)}")
    return EVALUATOR_CONFIGS[name]


def _check_lengths(lengths: torch.Tensor, limit: int, batch: int, what: str, minimum: int = 1) -> torch.Tensor:
    lengths = torch.as_tensor(lengths, dtype=torch.long).reshape(-1).cpu()
    if lengths.numel() != batch:
        raise InputError(f"got {lengths.numel()} {what} lengths for a batch of {batch}")
    if bool((lengths < minimum).any()) or bool((lengths > limit).any()):
        raise InputError(f"{what} lengths must lie in [{minimum}, {limit}]; got {lengths.tolist()}")
    return lengths


# ----------------------------------------------------------------------------------------------- encoders

class MovementEncoder(nn.Module):
    """(B, T, F−4) normalised features, lengths (B,) frames → (B, T/4, D_mov) movement latents."""

    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.mask_padding = cfg.mask_padding
        self.conv1 = nn.Conv1d(cfg.feature_dim - cfg.contact_dims, cfg.movement_hidden, 4, 2, 1)
        self.conv2 = nn.Conv1d(cfg.movement_hidden, cfg.movement_latent, 4, 2, 1)
        self.drop = nn.Dropout(cfg.dropout)
        self.act = nn.LeakyReLU(0.2)
        self.out = nn.Linear(cfg.movement_latent, cfg.movement_latent)

    @staticmethod
    def _mask(x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Zero time steps ≥ lengths: x (B, D, T) channels first."""
        keep = torch.arange(x.shape[-1], device=x.device)[None, :] < lengths.to(x.device)[:, None]
        return x * keep[:, None, :].to(x.dtype)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Encode features (B, T, F−4), lengths (B,) frames → movement latents (B, T/4, D_mov)."""
        h = x.transpose(1, 2)  # (B, F−4, T)
        if self.mask_padding:
            h = self._mask(h, lengths)
        h = self.act(self.drop(self.conv1(h)))  # (B, D_h, T/2)
        if self.mask_padding:
            h = self._mask(h, lengths // 2)
        h = self.act(self.drop(self.conv2(h)))  # (B, D_mov, T/4)
        return self.out(h.transpose(1, 2))  # (B, T/4, D_mov)


class _BiGRUHead(nn.Module):
    """Linear → bi-GRU (learned initial state, packed) → last states (B, 2H) → MLP → (B, D)."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.input_emb = nn.Linear(d_in, hidden)
        self.gru = nn.GRU(hidden, hidden, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.2),
                                        nn.Linear(hidden, d_out))
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden))  # (directions, 1, H)

    def encode(self, x: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """x (B, L, d_in), steps (B,) valid steps ≥ 1 → (B, D)."""
        emb = self.input_emb(x)
        packed = pack_padded_sequence(emb, steps.cpu(), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed, self.hidden.expand(-1, x.shape[0], -1).contiguous())  # (2, B, H)
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class MotionGRUEncoder(_BiGRUHead):
    """Movement latents (B, T/4, D_mov), steps (B,) → (B, D)."""

    def __init__(self, cfg: EvaluatorConfig):
        super().__init__(cfg.movement_latent, cfg.motion_hidden, cfg.embed_dim)

    def forward(self, movements: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """Embed movement latents (B, T/4, D_mov) with their valid steps (B,) → (B, D)."""
        return self.encode(movements, steps)


class TextGRUEncoder(_BiGRUHead):
    """Word vectors (B, L, D_word) [+ POS one-hots (B, L, 15)], lengths (B,) → (B, D)."""

    def __init__(self, cfg: EvaluatorConfig):
        super().__init__(cfg.word_dim, cfg.text_hidden, cfg.embed_dim)
        self.pos_emb = nn.Linear(cfg.pos_dim, cfg.word_dim) if cfg.pos_dim else None

    def forward(self, words: torch.Tensor, lengths: torch.Tensor, pos: torch.Tensor | None = None) -> torch.Tensor:
        """Embed word vectors (B, L, D_word) [+ POS one-hots (B, L, 15)], lengths (B,) tokens → (B, D)."""
        if self.pos_emb is not None:
            if pos is None:
                raise InputError("this text encoder was trained with POS one-hots; pass them")
            words = words + self.pos_emb(pos)
        return self.encode(words, lengths)


class TextMotionEvaluator(nn.Module):
    """The three encoders. Motions are normalised features (B, T, F) with lengths in frames (≥ 4)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        if not isinstance(config, EvaluatorConfig):
            raise TypeError(f"TextMotionEvaluator needs an EvaluatorConfig, got {type(config).__name__}")
        self.config = config
        self.movement = MovementEncoder(config)
        self.motion = MotionGRUEncoder(config)
        self.text = TextGRUEncoder(config)

    def embed_motion(self, motion: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """(B, T, F) normalised, lengths (B,) frames → (B, D)."""
        c = self.config
        if motion.dim() != 3 or motion.shape[-1] != c.feature_dim:
            raise InputError(f"motion must be (B, T, {c.feature_dim}) normalised features; got {tuple(motion.shape)}")
        lengths = _check_lengths(lengths, motion.shape[1], motion.shape[0], "motion", minimum=c.unit)
        movements = self.movement(motion[..., : c.feature_dim - c.contact_dims].float(), lengths)
        return self.motion(movements, lengths // c.unit)

    def embed_text(self, words: torch.Tensor, lengths: torch.Tensor, pos: torch.Tensor | None = None
                   ) -> torch.Tensor:
        """(B, L, D_word), lengths (B,) tokens [, POS (B, L, 15)] → (B, D)."""
        c = self.config
        if words.dim() != 3 or words.shape[-1] != c.word_dim:
            raise InputError(f"word inputs must be (B, L, {c.word_dim}); got {tuple(words.shape)}")
        lengths = _check_lengths(lengths, words.shape[1], words.shape[0], "text")
        return self.text(words.float(), lengths, None if pos is None else pos.float())

    def forward(self, motion: torch.Tensor, lengths: torch.Tensor, words: torch.Tensor, text_lengths: torch.Tensor,
                pos: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(text (B, D), motion (B, D)) embeddings of a batch of pairs (the training entry point)."""
        return self.embed_text(words, text_lengths, pos), self.embed_motion(motion, lengths)


# -------------------------------------------------------------------------------------------------- loss

class MatchingLoss(NamedTuple):
    """The contrastive matching loss and its positive and negative parts."""

    loss: torch.Tensor
    positive: torch.Tensor
    negative: torch.Tensor


def matching_loss(text: torch.Tensor, motion: torch.Tensor, margin: float, shift: int,
                  text_ids: torch.Tensor | None = None) -> MatchingLoss:
    """Guo et al.'s contrastive loss on (B, D) embeddings: mean d(tᵢ, mᵢ)² + mean max(0, m − d(tᵢ, m_{i+shift}))².

    The mismatched motion of text i is motion (i + shift) mod B, 1 ≤ shift < B. ``text_ids`` (B,) (one id per
    distinct caption) drops mismatched pairs that share the caption: with a small caption vocabulary, two
    samples of one caption are not a negative pair (Guo et al. do not need this on HumanML3D's free text).
    """
    b = text.shape[0]
    if b < 2 or not 1 <= shift < b:
        raise InputError(f"the matching loss needs a batch ≥ 2 and 1 ≤ shift < B; got B {b}, shift {shift}")
    pos = (text - motion).pow(2).sum(-1)
    idx = (torch.arange(b, device=text.device) + shift) % b
    d_neg = (text - motion[idx]).pow(2).sum(-1).clamp_min(1e-12).sqrt()
    neg = (margin - d_neg).clamp_min(0).pow(2)
    if text_ids is not None:
        keep = (text_ids != text_ids[idx]).to(neg.dtype)
        neg = (neg * keep).sum() / keep.sum().clamp_min(1.0)
    else:
        neg = neg.mean()
    pos = pos.mean()
    return MatchingLoss(pos + neg, pos, neg)


# ------------------------------------------------------------------------------------------ text front ends

class WordInputs(NamedTuple):
    """The text encoder's inputs: words (B, L, D_word), lengths (B,), POS one-hots (B, L, 15) or None."""

    words: torch.Tensor
    lengths: torch.Tensor
    pos: torch.Tensor | None


class TokenFeatureText:
    """Texts → per-token features of a :class:`pgr2m.model.text_encoder.TextEncoder` (MiniLM: [CLS] … [SEP]).

    Each text is encoded alone (a batch mate's padding would move the features by float noise, and the same
    text must always give the same bytes) and kept in a cache of at most ``cache_size`` texts."""

    def __init__(self, encoder, cache_size: int = 20_000):
        self.encoder = encoder
        self.dim = int(encoder.dim)
        self.pos_dim = 0
        self.spec = {"kind": "token_features", "text_encoder": dict(encoder.spec)}
        self.cache_size = int(cache_size)
        self._cache: dict[str, torch.Tensor] = {}

    def _one(self, text: str) -> torch.Tensor:
        vec = self._cache.get(text)
        if vec is None:
            f = self.encoder.encode([text])
            vec = f.tokens[0, f.mask[0]].clone()  # (L, D_word)
            if len(self._cache) >= self.cache_size:
                self._cache.clear()
            self._cache[text] = vec
        return vec

    def __call__(self, texts: Sequence[str], tokens: Sequence[Sequence[str]] | None = None) -> WordInputs:
        """Turn texts into the text encoder's inputs: per-token vectors of the text encoder (no POS)."""
        rows = [self._one(t) for t in texts]
        lengths = torch.tensor([r.shape[0] for r in rows])
        words = torch.zeros(len(rows), int(lengths.max()), self.dim)
        for i, r in enumerate(rows):
            words[i, : r.shape[0]] = r
        return WordInputs(words, lengths, None)


# --------------------------------------------------------------------------------------------- the bundle

class Evaluator:
    """A trained evaluator with its text front end and the normalisation its motions need.

    ``embed_motions`` takes **raw** (de-normalised) features and applies ``(x − mean) / std`` itself, so a
    generator and the evaluator need not share statistics. All embeddings come back as float32 numpy (B, D).
    """

    def __init__(self, model: TextMotionEvaluator, text, mean: np.ndarray,
                 std: np.ndarray, source: str = "", pad_to: int | None = None):
        f = model.config.feature_dim
        self.mean = np.asarray(mean, np.float32).reshape(-1)
        self.std = np.asarray(std, np.float32).reshape(-1)
        if self.mean.shape != (f,) or self.std.shape != (f,):
            raise InputError(f"evaluator mean/std must have {f} values; got {self.mean.shape}, {self.std.shape}")
        if text.dim != model.config.word_dim or text.pos_dim != model.config.pos_dim:
            raise InputError(f"the text front end gives {text.dim}-d words / {text.pos_dim} POS tags but the "
                             f"evaluator expects {model.config.word_dim} / {model.config.pos_dim}")
        self.model = model.eval()
        self.text = text
        self.source = source
        self.pad_to = pad_to

    @property
    def config(self) -> EvaluatorConfig:
        """The network's config."""
        return self.model.config

    @property
    def device(self) -> torch.device:
        """The device the weights are on."""
        return self.model.text.hidden.device

    def normalise(self, features: np.ndarray) -> np.ndarray:
        """Normalise raw features (…, F) with the evaluator's own mean and std."""
        return (np.asarray(features, np.float32) - self.mean) / self.std

    @torch.no_grad()
    def embed_texts(self, texts: Sequence[str], tokens: Sequence[Sequence[str]] | None = None) -> np.ndarray:
        """Embed captions (and their "word/POS" tokens, which GloVe text needs) → (B, D)."""
        w = self.text(list(texts), tokens)
        pos = None if w.pos is None else w.pos.to(self.device)
        return self.model.embed_text(w.words.to(self.device), w.lengths, pos).cpu().numpy()

    @torch.no_grad()
    def embed_motions(self, features: Sequence[np.ndarray], normalised: bool = False) -> np.ndarray:
        """Embed a list of (T_i, F) feature arrays (raw unless ``normalised``) → (B, D); T_i cropped to ×4."""
        f = self.config.feature_dim
        arrays = []
        for i, x in enumerate(features):
            x = np.asarray(x, np.float32)
            if x.ndim != 2 or x.shape[1] != f or x.shape[0] < self.config.unit:
                raise InputError(f"motion {i} has shape {x.shape}; expected (T ≥ 4, {f}) features")
            arrays.append(x if normalised else self.normalise(x))
        lengths = torch.tensor([a.shape[0] for a in arrays])
        t = max(int(lengths.max()), self.pad_to or 0)
        batch = torch.zeros(len(arrays), t, f)
        for i, a in enumerate(arrays):
            batch[i, : a.shape[0]] = torch.from_numpy(a)
        return self.model.embed_motion(batch.to(self.device), lengths).cpu().numpy()

    # ------------------------------------------------------------------------------------------ storage
    def extra(self) -> dict:
        """Return what a checkpoint records besides the weights: the text front end and the normalisation."""
        return {"text": self.text.spec, "mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def load(cls, path: str | os.PathLike, map_location: str = "cpu",
             glove: str | os.PathLike | None = None) -> Evaluator:
        """Load a ``pgr2m train evaluator`` run (its best, else last checkpoint) or checkpoint folder.

        ``glove`` overrides the GloVe folder an evaluator trained with GloVe text recorded. Guo et al.'s
        released ``finest.tar`` loads through :func:`pgr2m.interop.load_evaluator`."""
        from pgr2m.model.checkpoint import is_checkpoint, load_checkpoint, model_from_checkpoint

        p = Path(path)
        folder = next((q for q in (p, p / "best", p / "last") if is_checkpoint(q)), None)
        if folder is None:
            raise InputError(f"{p}: not an evaluator run or checkpoint (no best/ or last/); an official "
                             "finest.tar loads with pgr2m.interop.load_evaluator")
        ck = load_checkpoint(folder, kind=CHECKPOINT_KIND, map_location=map_location)
        model = model_from_checkpoint(ck, TextMotionEvaluator, EvaluatorConfig)
        spec = ck.extra.get("text", {})
        if spec.get("kind") == "glove":
            from pgr2m.evaluation.glove import GloveText

            text = GloveText(glove or spec["path"])
        else:
            from pgr2m.model.text_encoder import text_encoder_from_spec

            text = TokenFeatureText(text_encoder_from_spec(spec.get("text_encoder", {})))
        return cls(model.to(map_location), text, np.asarray(ck.extra["mean"]), np.asarray(ck.extra["std"]),
                   source=str(folder))


def with_text_dims(cfg: EvaluatorConfig, word_dim: int, pos_dim: int) -> EvaluatorConfig:
    """Return the preset with the text front end's word width and POS count."""
    return replace(cfg, word_dim=int(word_dim), pos_dim=int(pos_dim))
