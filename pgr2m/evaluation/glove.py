"""GloVe text front end of the text–motion matching evaluator (Guo et al.'s word vectorizer rules).

:class:`GloveText` turns ``word/POS`` token strings into GloVe-300 vectors plus 15-way POS one-hots: sos / eos,
crop to 20 tokens, pad with unk to 22; VIP words take their VIP class. The ``our_vab_idx.pkl`` word index is read
by an unpickler that refuses every class, so only plain data loads. Used by evaluators trained with GloVe text
and by Guo et al.'s released evaluator (:mod:`pgr2m.interop.official_evaluator`).
"""

from __future__ import annotations

import json
import os
import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import WordInputs

__all__ = ["POS_TAGS", "VIP_WORDS", "MAX_TEXT_TOKENS", "GloveText"]


#: Guo et al.'s 15 POS classes (utils/word_vectorizer.py) [belief: from memory of the reference code]
POS_TAGS: tuple[str, ...] = ("VERB", "NOUN", "DET", "ADP", "NUM", "AUX", "PRON", "ADJ", "ADV", "Loc_VIP",
                             "Body_VIP", "Obj_VIP", "Act_VIP", "Desc_VIP", "OTHER")
#: words that take a VIP class instead of their POS (official code) [belief: from memory of the reference code]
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
MAX_TEXT_TOKENS = 20  # official code: crop to 20 tokens, then sos/eos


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
        """Turn captions' "word/POS" tokens into GloVe word vectors and POS one-hots (official code)."""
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
