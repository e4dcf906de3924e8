"""The text–motion matching evaluator of Guo et al. (CVPR 2022), the embedding space of every generation metric.

Three encoders (reference §7.1) map a text and a motion into one D-wide space where matched pairs lie close:

* :class:`MovementEncoder` — motion features without the 4 foot-contact dims (B, T, F−4) → two stride-2 convs
  (k4, p1; dropout 0.2, LeakyReLU 0.2) and a linear layer → (B, T/4, D_mov);
* :class:`MotionGRUEncoder` — linear, bidirectional GRU with a learned initial state over the first T/4 steps,
  the last forward and backward states → MLP (Linear, LayerNorm, LeakyReLU 0.2, Linear) → (B, D);
* :class:`TextGRUEncoder` — per-token word vectors (+ a linear embedding of the POS one-hot) → the same
  GRU + MLP → (B, D).

Here the text side reads the **default text encoder's per-token features** (all-MiniLM-L6-v2, 384-d, no POS),
since GloVe is not available offline; users with Guo's bundle load ``finest.tar`` (Comp_v6_KLD005) and GloVe
with :func:`load_official_evaluator` (GloVe-300 + 15-way POS, reference §1.8 token rules).

Padding never changes an embedding (``mask_padding``): frames past a motion's length are zeroed before each
convolution, so a padded motion and the same motion alone embed identically; the GRUs run packed. The official
evaluator did not mask between its convolutions; its loader sets ``mask_padding=False`` and pads to 196 frames,
as the reference does.

Training (:func:`train_evaluator`, on :mod:`pgr2m.training`'s loop) uses Guo et al.'s contrastive loss
(:func:`matching_loss`): matched pairs pulled together (d²), each text and the motion of another sample of the
batch pushed past a margin (max(0, m − d)²), m = 10. Guo et al. pre-train the movement encoder as a
reconstruction autoencoder and freeze it; here all three encoders train jointly from scratch with the matching
loss alone — one stage, one loss, and on our small caption vocabulary the joint run reaches a useful space in
minutes on a CPU (bench/bench_evaluator.py); the autoencoder stage is not implemented.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from .dataset import TextMotionSamples
from .errors import InputError

__all__ = [
    "EvaluatorConfig", "EVALUATOR_CONFIGS", "evaluator_config", "CHECKPOINT_KIND", "MovementEncoder",
    "MotionGRUEncoder", "TextGRUEncoder", "TextMotionEvaluator", "WordInputs", "TokenFeatureText",
    "GloveText", "Evaluator", "matching_loss", "MatchingLoss", "OfficialKey", "OFFICIAL_KEYS",
    "map_official_state_dict", "load_official_evaluator", "POS_TAGS", "VIP_WORDS",
]

log = logging.getLogger(__name__)

CHECKPOINT_KIND = "t2m_evaluator"


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes of the evaluator. Defaults: Guo et al.'s Comp_v6_KLD005 (reference §7.1, [belief] 512/1024 sizes)."""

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
        """Zero time steps ≥ lengths: x (B, C, T)."""
        keep = torch.arange(x.shape[-1], device=x.device)[None, :] < lengths.to(x.device)[:, None]
        return x * keep[:, None, :].to(x.dtype)

    def forward(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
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
        return self.encode(movements, steps)


class TextGRUEncoder(_BiGRUHead):
    """Word vectors (B, L, D_word) [+ POS one-hots (B, L, 15)], lengths (B,) → (B, D)."""

    def __init__(self, cfg: EvaluatorConfig):
        super().__init__(cfg.word_dim, cfg.text_hidden, cfg.embed_dim)
        self.pos_emb = nn.Linear(cfg.pos_dim, cfg.word_dim) if cfg.pos_dim else None

    def forward(self, words: torch.Tensor, lengths: torch.Tensor, pos: torch.Tensor | None = None) -> torch.Tensor:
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
        """(B, L, D_word), lengths (B,) tokens [, POS (B, L, P)] → (B, D)."""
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
    """Texts → per-token features of a :class:`pgr2m.text_encoder.TextEncoder` (MiniLM: [CLS] … [SEP]).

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
        rows = [self._one(t) for t in texts]
        lengths = torch.tensor([r.shape[0] for r in rows])
        words = torch.zeros(len(rows), int(lengths.max()), self.dim)
        for i, r in enumerate(rows):
            words[i, : r.shape[0]] = r
        return WordInputs(words, lengths, None)


#: Guo et al.'s 15 POS classes (utils/word_vectorizer.py) [belief: from memory of the reference code]
POS_TAGS: tuple[str, ...] = ("VERB", "NOUN", "DET", "ADP", "NUM", "AUX", "PRON", "ADJ", "ADV", "Loc_VIP",
                             "Body_VIP", "Obj_VIP", "Act_VIP", "Desc_VIP", "OTHER")
#: words that take a VIP class instead of their POS (reference §1.8) [belief: from memory of the reference code]
VIP_WORDS: dict[str, frozenset[str]] = {
    "Loc_VIP": frozenset("left right clockwise counterclockwise anticlockwise forward back backward up down "
                         "straight curve".split()),
    "Body_VIP": frozenset("arm chin foot feet face hand mouth leg waist eye knee shoulder thigh".split()),
    "Obj_VIP": frozenset("stair dumbbell chair window floor car ball handrail baseball basketball".split()),
    "Act_VIP": frozenset("walk run swing pick bring kick put squat throw hop dance jump turn stumble stop sit "
                         "lift lower raise wash stand kneel stroll rub bend balance flap jog shuffle lean "
                         "rotate spin spread climb".split()),
    "Desc_VIP": frozenset("slowly carefully fast careful slow quickly happy angry sad happily angrily "
                          "sadly".split()),
}
MAX_TEXT_TOKENS = 20  # reference §1.8: crop to 20 tokens, then sos/eos


class _NoCodeUnpickler(pickle.Unpickler):
    """Reads pickles of plain lists / dicts / strings / numbers only: any class or function is refused."""

    def find_class(self, module: str, name: str):
        raise InputError(f"refusing to load {module}.{name} from a GloVe pickle (only plain data is read)")


class GloveText:
    """``word/POS`` token strings → GloVe-300 vectors and 15-way POS one-hots (Guo et al.'s vectorizer rules).

    ``folder`` holds ``our_vab_data.npy`` (V, 300) with ``our_vab_idx.pkl`` (word → row; a plain-data pickle
    read without code), or ``our_vab_idx.json``; or a GloVe text file (``word v1 … v300`` per line).
    """

    def __init__(self, folder: str | os.PathLike, prefix: str = "our_vab"):
        path = Path(folder)
        if path.is_file():
            self.vectors, self.index = self._read_text(path)
        elif (path / f"{prefix}_data.npy").is_file():
            self.vectors = np.load(path / f"{prefix}_data.npy", allow_pickle=False).astype(np.float32)
            if (path / f"{prefix}_idx.json").is_file():
                import json

                self.index = {str(k): int(v) for k, v in json.loads((path / f"{prefix}_idx.json").read_text()).items()}
            elif (path / f"{prefix}_idx.pkl").is_file():
                with open(path / f"{prefix}_idx.pkl", "rb") as fh:
                    self.index = {str(k): int(v) for k, v in _NoCodeUnpickler(fh).load().items()}
            else:
                raise InputError(f"{path}: missing {prefix}_idx.pkl (or .json), the GloVe word index")
        else:
            raise InputError(f"{path}: no GloVe files (expected {prefix}_data.npy + {prefix}_idx.pkl, or a "
                             "GloVe text file)")
        if "unk" not in self.index:
            raise InputError(f"{path}: the GloVe vocabulary has no 'unk' entry")
        self.dim = int(self.vectors.shape[1])
        self.pos_dim = len(POS_TAGS)
        self.spec = {"kind": "glove", "path": str(path)}
        self._vip = {w: tag for tag, words in VIP_WORDS.items() for w in words}

    @staticmethod
    def _read_text(path: Path) -> tuple[np.ndarray, dict[str, int]]:
        rows, index = [], {}
        for line in path.read_text(encoding="utf-8").splitlines():
            parts = line.rstrip().split(" ")
            if len(parts) > 2:
                index[parts[0]] = len(rows)
                rows.append(np.asarray(parts[1:], dtype=np.float32))
        if not rows:
            raise InputError(f"{path}: no 'word v1 v2 …' lines")
        return np.stack(rows), index

    def _token(self, token: str) -> tuple[np.ndarray, int]:
        word, _, pos = token.partition("/")
        if word in self.index:
            tag = self._vip.get(word, pos)
            return self.vectors[self.index[word]], POS_TAGS.index(tag) if tag in POS_TAGS else len(POS_TAGS) - 1
        return self.vectors[self.index["unk"]], len(POS_TAGS) - 1

    def __call__(self, texts: Sequence[str], tokens: Sequence[Sequence[str]] | None = None) -> WordInputs:
        if tokens is None or len(tokens) != len(texts):
            raise InputError("the GloVe text encoder needs each caption's 'word/POS' tokens")
        seqs, lengths = [], []
        for toks in tokens:
            toks = list(toks)[:MAX_TEXT_TOKENS]
            seq = ["sos/OTHER", *toks, "eos/OTHER"]
            lengths.append(len(seq))
            seqs.append(seq + ["unk/OTHER"] * (MAX_TEXT_TOKENS + 2 - len(seq)))
        words = torch.zeros(len(seqs), MAX_TEXT_TOKENS + 2, self.dim)
        pos = torch.zeros(len(seqs), MAX_TEXT_TOKENS + 2, self.pos_dim)
        for i, seq in enumerate(seqs):
            for j, tok in enumerate(seq):
                vec, tag = self._token(tok)
                words[i, j] = torch.from_numpy(vec)
                pos[i, j, tag] = 1.0
        return WordInputs(words, torch.tensor(lengths), pos)


# --------------------------------------------------------------------------------------------- the bundle

class Evaluator:
    """A trained evaluator with its text front end and the normalisation its motions need.

    ``embed_motions`` takes **raw** (de-normalised) features and applies ``(x − mean) / std`` itself, so a
    generator and the evaluator need not share statistics. All embeddings come back as float32 numpy (B, D).
    """

    def __init__(self, model: TextMotionEvaluator, text: TokenFeatureText | GloveText, mean: np.ndarray,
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
        return self.model.config

    @property
    def device(self) -> torch.device:
        return self.model.text.hidden.device

    def normalise(self, features: np.ndarray) -> np.ndarray:
        return (np.asarray(features, np.float32) - self.mean) / self.std

    @torch.no_grad()
    def embed_texts(self, texts: Sequence[str], tokens: Sequence[Sequence[str]] | None = None) -> np.ndarray:
        w = self.text(list(texts), tokens)
        pos = None if w.pos is None else w.pos.to(self.device)
        return self.model.embed_text(w.words.to(self.device), w.lengths, pos).cpu().numpy()

    @torch.no_grad()
    def embed_motions(self, features: Sequence[np.ndarray], normalised: bool = False) -> np.ndarray:
        """A list of (T_i, F) feature arrays (raw unless ``normalised``) → (B, D); T_i cropped to ×4 frames."""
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
        return {"text": self.text.spec, "mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def load(cls, path: str | os.PathLike, map_location: str = "cpu", glove: str | os.PathLike | None = None,
             meta: str | os.PathLike | None = None) -> Evaluator:
        """A ``pgr2m train evaluator`` run (its best, else last checkpoint) or checkpoint folder; or an official
        ``finest.tar`` (file or a folder holding ``text_mot_match/model/finest.tar``) with ``glove`` and
        ``meta`` (the folder with mean.npy / std.npy)."""
        from .checkpoint import config_from_dict, is_checkpoint, load_checkpoint

        p = Path(path)
        folder = next((q for q in (p, p / "best", p / "last") if is_checkpoint(q)), None)
        if folder is None:
            official = _find_official(p)
            if official is None:
                raise InputError(f"{p}: not an evaluator run or checkpoint (no best/ or last/) nor an official "
                                 "finest.tar")
            if glove is None or meta is None:
                raise InputError("an official evaluator needs --glove (GloVe folder) and --meta (mean.npy/std.npy)")
            return load_official_evaluator(official, glove, meta, map_location)
        ck = load_checkpoint(folder, kind=CHECKPOINT_KIND, map_location=map_location)
        model = TextMotionEvaluator(config_from_dict(EvaluatorConfig, ck.config))
        model.load_state_dict(ck.state_dict)
        spec = ck.extra.get("text", {})
        if spec.get("kind") == "glove":
            text = GloveText(glove or spec["path"])
        else:
            from .text_encoder import text_encoder_from_spec

            text = TokenFeatureText(text_encoder_from_spec(spec.get("text_encoder", {})))
        return cls(model.to(map_location), text, np.asarray(ck.extra["mean"]), np.asarray(ck.extra["std"]),
                   source=str(folder))


# ----------------------------------------------------------------------------------- official weights

class OfficialKey(NamedTuple):
    """``finest.tar`` holds one state dict per encoder; ``official`` prefix → ours."""

    entry: str  # top-level key of the checkpoint dict
    official: str  # parameter-name prefix inside that state dict
    ours: str  # prefix in :class:`TextMotionEvaluator`


OFFICIAL_KEYS: tuple[OfficialKey, ...] = (
    OfficialKey("movement_encoder", "main.0.", "movement.conv1."),  # Conv1d(259→512, k4, s2, p1)
    OfficialKey("movement_encoder", "main.3.", "movement.conv2."),  # after Dropout (1), LeakyReLU (2)
    OfficialKey("movement_encoder", "out_net.", "movement.out."),
    OfficialKey("motion_encoder", "", "motion."),  # input_emb, gru, output_net.{0,1,3}, hidden: same names
    OfficialKey("text_encoder", "", "text."),  # pos_emb, input_emb, gru, output_net, hidden: same names
)


def map_official_state_dict(blob: Mapping[str, Mapping[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The three state dicts of ``finest.tar`` → one :class:`TextMotionEvaluator` state dict."""
    out: dict[str, torch.Tensor] = {}
    for entry in dict.fromkeys(k.entry for k in OFFICIAL_KEYS):
        if entry not in blob:
            raise InputError(f"official evaluator checkpoint lacks {entry!r} (has {sorted(blob)})")
        rules = [k for k in OFFICIAL_KEYS if k.entry == entry]
        for name, tensor in blob[entry].items():
            rule = next((r for r in rules if name.startswith(r.official)), None)
            if rule is None:
                raise InputError(f"official evaluator: unexpected parameter {entry}.{name}")
            out[rule.ours + name[len(rule.official):]] = tensor
    return out


def _official_config(state: Mapping[str, torch.Tensor], feature_dim: int) -> EvaluatorConfig:
    return EvaluatorConfig(
        feature_dim=feature_dim, contact_dims=feature_dim - int(state["movement.conv1.weight"].shape[1]),
        movement_hidden=int(state["movement.conv1.weight"].shape[0]),
        movement_latent=int(state["movement.conv2.weight"].shape[0]),
        motion_hidden=int(state["motion.hidden"].shape[-1]), text_hidden=int(state["text.hidden"].shape[-1]),
        embed_dim=int(state["text.output_net.3.weight"].shape[0]),
        word_dim=int(state["text.input_emb.weight"].shape[1]),
        pos_dim=int(state["text.pos_emb.weight"].shape[1]) if "text.pos_emb.weight" in state else 0,
        mask_padding=False)


def _find_official(p: Path) -> Path | None:
    for q in (p, p / "finest.tar", p / "model" / "finest.tar", p / "text_mot_match" / "model" / "finest.tar"):
        if q.is_file():
            return q
    return None


def load_official_evaluator(path: str | os.PathLike, glove: str | os.PathLike, meta: str | os.PathLike,
                            map_location: str = "cpu") -> Evaluator:
    """Guo et al.'s ``finest.tar`` (read with ``torch.load(weights_only=True)``), GloVe, and the meta mean/std.

    Motions are padded to 196 frames and not masked between convolutions, as the reference evaluates."""
    file = _find_official(Path(path))
    if file is None:
        raise InputError(f"{path}: no finest.tar (expected text_mot_match/model/finest.tar)")
    try:
        blob = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # a non-weights pickle, or a damaged file
        raise InputError(f"{file}: cannot be read as weights only ({exc})") from exc
    state = map_official_state_dict(blob)
    meta = Path(meta)
    mean = np.load(meta / "mean.npy", allow_pickle=False) if (meta / "mean.npy").is_file() else None
    std = np.load(meta / "std.npy", allow_pickle=False) if (meta / "std.npy").is_file() else None
    if mean is None or std is None:
        raise InputError(f"{meta}: expected mean.npy and std.npy (the evaluator bundle's meta folder)")
    cfg = _official_config(state, int(mean.shape[-1]))
    model = TextMotionEvaluator(cfg)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise InputError(f"{file}: weights do not fit (missing {missing[:4]}, unexpected {unexpected[:4]})")
    return Evaluator(model.to(map_location), GloveText(glove), mean, std, source=str(file), pad_to=196)


def with_text_dims(cfg: EvaluatorConfig, word_dim: int, pos_dim: int) -> EvaluatorConfig:
    """The preset with the text front end's word width and POS count."""
    return replace(cfg, word_dim=int(word_dim), pos_dim=int(pos_dim))


# ----------------------------------------------------------------------------------------------- samples

class MatchingItem(NamedTuple):
    """One (caption, motion) pair: raw features (T, F) float32 with T = length, a multiple of 4."""

    text: str
    tokens: tuple[str, ...]
    features: np.ndarray
    length: int
    name: str


class MatchingSamples(TextMotionSamples):
    """Test / training pairs with the evaluation loader's rules (reference §1.8): 40 ≤ T < 200 frames, sub-span
    captions as entries, one random caption, length ⌊L/4⌋·4 with probability 2/3 and (⌊L/4⌋ − 1)·4 with
    probability 1/3, at a random position. ``rng``: a ``random.Random`` (or the ``random`` module itself, whose
    state the training loop checkpoints)."""

    def __init__(self, dataset, seed: int = 0, min_len: int = 40, max_len: int = 200, rng=None):
        super().__init__(dataset, min_len=min_len, max_len=max_len, unit=4, seed=seed)
        if rng is not None:
            self._rng = rng

    def reseed(self, seed: int) -> None:
        self._rng = random.Random(seed)

    def __getitem__(self, i: int) -> MatchingItem:
        e = self.entries[i]
        caption = self._rng.choice(e.captions)
        n = e.stop - e.start
        units = n // 4 - (1 if self._rng.random() < 1 / 3 and n // 4 > 1 else 0)
        length = units * 4
        start = e.start + self._rng.randint(0, n - length)
        feats = self.ds.features(e.name)[start: start + length]  # raw (T, F)
        return MatchingItem(caption.text, tuple(caption.tokens), np.ascontiguousarray(feats), length, e.name)


# ---------------------------------------------------------------------------------------------- training

def _text_id(text: str) -> int:
    return int.from_bytes(hashlib.sha1(text.encode("utf-8")).digest()[:7], "little")


class _TrainingPairs(torch.utils.data.Dataset):
    """dict(motion (T, F) normalised, length, words (L, D_word), text_length, text_id[, pos (L, P)])."""

    def __init__(self, samples, text, mean: np.ndarray, std: np.ndarray):
        self.samples, self.text = samples, text
        self.mean, self.std = mean, std

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        it = self.samples[i]
        w = self.text([it.text], [it.tokens])
        n = int(w.lengths[0])
        out = {"motion": torch.from_numpy((it.features - self.mean) / self.std), "length": torch.tensor(it.length),
               "words": w.words[0, :n], "text_length": torch.tensor(n), "text_id": torch.tensor(_text_id(it.text))}
        if w.pos is not None:
            out["pos"] = w.pos[0, :n]
        return out


def collate_pairs(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Pad motions and words to the longest of the batch: motion (B, T, F), words (B, L, D_word)."""
    def pad(key: str) -> torch.Tensor:
        t = max(it[key].shape[0] for it in items)
        return torch.stack([nn.functional.pad(it[key], (0, 0, 0, t - it[key].shape[0])) for it in items])

    out = {k: pad(k) for k in ("motion", "words") + (("pos",) if "pos" in items[0] else ())}
    for k in ("length", "text_length", "text_id"):
        out[k] = torch.stack([it[k] for it in items])
    return out


def evaluator_step(model: nn.Module, batch: dict[str, torch.Tensor], step: int):
    """One training step: the matching loss with a random shift 1 ≤ s < B for the mismatched pairs."""
    from .training import StepOutput

    core = model.module if hasattr(model, "module") else model
    text, motion = model(batch["motion"], batch["length"], batch["words"], batch["text_length"], batch.get("pos"))
    shift = int(torch.randint(1, text.shape[0], ()))
    out = matching_loss(text, motion, core.config.margin, shift, batch["text_id"])
    with torch.no_grad():
        dist = (text[:, None] - motion[None]).pow(2).sum(-1)  # (B, B)
        top1 = (dist.argmin(1) == torch.arange(text.shape[0], device=text.device)).float().mean()
    return StepOutput(out.loss, {"positive": out.positive, "negative": out.negative, "batch_top1": top1})



def _train_configs():
    from .training import TrainConfig

    # paper: Guo et al. train with Adam at 1e-4, batch 32 [belief]; the step count is ours (no epoch schedule
    # here). small: sized for the Bandai Namco train split on a 2-core CPU. tiny: tests.
    return {
        "paper": TrainConfig(steps=100_000, batch_size=32, lr=1e-4, betas=(0.9, 0.999), weight_decay=0.0,
                             warmup_steps=0, milestones=(), eval_every=2000, log_every=100,
                             checkpoint_every=2000, seed=123),
        "small": TrainConfig(steps=3000, batch_size=32, lr=3e-4, betas=(0.9, 0.999), weight_decay=0.0,
                             warmup_steps=100, milestones=(2400,), gamma=0.3, eval_every=500, log_every=25,
                             checkpoint_every=500, seed=123),
        "tiny": TrainConfig(steps=30, batch_size=4, lr=1e-2, betas=(0.9, 0.999), weight_decay=0.0,
                            warmup_steps=0, milestones=(), eval_every=15, log_every=5, checkpoint_every=15, seed=0),
    }


def make_text_front_end(spec: str, config_name: str):
    """``default`` (MiniLM tokens; ``hashed:16`` for tiny), ``minilm``, ``hashed[:DIM]``, ``clip:PATH`` or
    ``glove:PATH`` (GloVe-300 + POS, the reference's inputs)."""
    from .text_encoder import HashedBagOfWords, MiniLMEncoder, text_encoder_from_spec

    if spec == "default":
        spec = "hashed:16" if config_name == "tiny" else "minilm"
    if spec == "minilm":
        return TokenFeatureText(MiniLMEncoder())
    if spec.startswith("hashed"):
        return TokenFeatureText(HashedBagOfWords(int(spec.split(":", 1)[1]) if ":" in spec else 64))
    if spec.startswith("clip:"):
        return TokenFeatureText(text_encoder_from_spec({"backend": "clip", "path": spec[5:]}))
    if spec.startswith("glove:"):
        return GloveText(spec[6:])
    raise InputError(f"text encoder {spec!r}: expected default, minilm, hashed[:DIM], clip:PATH or glove:PATH")


@torch.no_grad()
def embed_pairs(evaluator: Evaluator, items: Sequence[MatchingItem], batch_size: int = 32
                ) -> tuple[np.ndarray, np.ndarray]:
    """(text (N, D), motion (N, D)) embeddings of ground-truth pairs."""
    texts, motions = [], []
    for s in range(0, len(items), batch_size):
        chunk = items[s: s + batch_size]
        texts.append(evaluator.embed_texts([it.text for it in chunk], [it.tokens for it in chunk]))
        motions.append(evaluator.embed_motions([it.features for it in chunk]))
    return np.concatenate(texts), np.concatenate(motions)


def _validator(val: MatchingSamples | None, text, mean: np.ndarray, std: np.ndarray, batch_size: int):
    if val is None or len(val) < 2:
        return None
    from .evaluation import matching_scores

    order = np.random.default_rng(0).permutation(len(val))  # batches mix clips, as the shuffled test loader

    def validate(model: TextMotionEvaluator, step: int) -> dict[str, float]:
        val.reseed(0)  # the same crops and captions at every validation
        items = [val[int(i)] for i in order]
        ev = Evaluator(model, text, mean, std)
        t, m = embed_pairs(ev, items, batch_size)
        model.eval()
        tt, mm = torch.from_numpy(t), torch.from_numpy(m)
        ids = torch.tensor([_text_id(it.text) for it in items])
        loss = matching_loss(tt, mm, model.config.margin, 1, ids)
        bs = min(32, len(items))
        scores = matching_scores(t, m, batch_size=bs, top_k=min(3, bs))
        out = {"val_loss": float(loss.loss), "val_positive": float(loss.positive), "val_mm_dist": scores.mm_dist}
        for k, r in enumerate(scores.r_precision, start=1):
            out[f"val_top{k}"] = r
        return out

    return validate


def train_evaluator(data: str | os.PathLike, out: str | os.PathLike, config: str = "small",
                    text_encoder: str = "default", steps: int | None = None, batch_size: int | None = None,
                    lr: float | None = None, seed: int | None = None, resume: bool = False,
                    progress: bool = True):
    """Train the matching evaluator on ``data``'s train split (validation on its val split, if any).

    ``OUT/best`` is selected on the validation R-precision top-1 (batches of 32 shuffled pairs: what the
    evaluator is for; Guo et al. select on the validation loss, logged beside it with MM-Dist). Returns
    :class:`pgr2m.training.TrainResult`."""
    from .dataset import MotionDataset
    from .training import train

    recipes = _train_configs()
    if config not in recipes:
        raise InputError(f"unknown evaluator config {config!r}; expected one of {sorted(recipes)}")
    recipe = replace(recipes[config], **{k: v for k, v in (("steps", steps), ("batch_size", batch_size),
                                                           ("lr", lr), ("seed", seed)) if v is not None})
    train_data = MotionDataset(data, "train")
    text = make_text_front_end(text_encoder, config)
    cfg = with_text_dims(replace(evaluator_config(config), feature_dim=train_data.feature_dim), text.dim,
                         text.pos_dim)
    try:
        val_data = MotionDataset(data, "val")
        val = MatchingSamples(val_data, seed=0) if len(val_data) else None
    except InputError:
        val = None
    mean, std = train_data.mean, train_data.std
    pairs = _TrainingPairs(MatchingSamples(train_data, rng=random), text, mean, std)
    model = TextMotionEvaluator(cfg)
    extra = {"text": text.spec, "mean": mean.tolist(), "std": std.tolist(), "config_name": config,
             "data": str(Path(data).resolve()), "normalisation": train_data.normalisation}
    return train(model=model, dataset=pairs, step_fn=evaluator_step, config=recipe, out=out, kind=CHECKPOINT_KIND,
                 model_config=cfg, validate=_validator(val, text, mean, std, recipe.batch_size),
                 select="val_top1" if val is not None else None, select_mode="max", collate_fn=collate_pairs,
                 resume=resume,
                 extra=extra, progress=progress)
