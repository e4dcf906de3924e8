"""Guo et al.'s released evaluator for users who have it: ``finest.tar`` (Comp_v6_KLD005), GloVe and the meta
mean / std (reference §7.1, §1.8).

* :class:`GloveText` — ``word/POS`` token strings → GloVe-300 vectors + 15-way POS one-hots with the evaluation
  loader's rules (sos / eos, crop to 20 tokens, pad with unk to 22; VIP words take their VIP class). The
  ``our_vab_idx.pkl`` word index is read by an unpickler that refuses every class, so only plain data loads.
* :data:`OFFICIAL_KEYS` / :func:`map_official_state_dict` — the typed key map from the three official state
  dicts onto :class:`pgr2m.evaluation.evaluator.TextMotionEvaluator`;
* :func:`load_official_evaluator` — ``torch.load(weights_only=True)``, sizes from the tensor shapes, motions
  padded to 196 frames and not masked between convolutions, as the reference evaluates.
"""

from __future__ import annotations

import json
import os
import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import Evaluator, EvaluatorConfig, TextMotionEvaluator, WordInputs

__all__ = ["POS_TAGS", "VIP_WORDS", "MAX_TEXT_TOKENS", "GloveText", "OfficialKey", "OFFICIAL_KEYS",
           "map_official_state_dict", "find_official", "load_official_evaluator"]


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


def find_official(p: Path) -> Path | None:
    for q in (p, p / "finest.tar", p / "model" / "finest.tar", p / "text_mot_match" / "model" / "finest.tar"):
        if q.is_file():
            return q
    return None


def load_official_evaluator(path: str | os.PathLike, glove: str | os.PathLike, meta: str | os.PathLike,
                            map_location: str = "cpu") -> Evaluator:
    """Guo et al.'s ``finest.tar`` (read with ``torch.load(weights_only=True)``), GloVe, and the meta mean/std.

    Motions are padded to 196 frames and not masked between convolutions, as the reference evaluates."""
    file = find_official(Path(path))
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
