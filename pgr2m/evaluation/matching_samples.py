"""The evaluator's (caption, motion) pairs, cut by the official evaluation loader's rules, and their embeddings.

:class:`MatchingSamples` draws one caption per entry and crops its motion (lengths a multiple of 4) as the
official loader does; :func:`embed_pairs` embeds ground-truth pairs with an :class:`~.evaluator.Evaluator`.
Shapes: N pairs, T frames, F features, D the evaluator's width.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from pgr2m.data.dataset import TextMotionSamples

if TYPE_CHECKING:
    from pgr2m.evaluation.evaluator import Evaluator

__all__ = ["MatchingItem", "MatchingSamples", "embed_pairs"]


class MatchingItem(NamedTuple):
    """One (caption, motion) pair: raw features (T, F) float32 with T = length, a multiple of 4."""

    text: str
    tokens: tuple[str, ...]
    features: np.ndarray
    length: int
    name: str


class MatchingSamples(TextMotionSamples):
    """Test / training pairs with the evaluation loader's rules (official code).

    The rules: 40 ≤ T < 200 frames, sub-span captions as entries, one random caption, length ⌊T/4⌋·4 with
    probability 2/3 and (⌊T/4⌋ − 1)·4 with probability 1/3, at a random position. ``rng``: a
    ``random.Random`` (or the ``random`` module itself, whose state the training loop checkpoints)."""

    def __init__(self, dataset, seed: int = 0, min_len: int = 40, max_len: int = 200, rng=None):
        super().__init__(dataset, min_len=min_len, max_len=max_len, unit=4, seed=seed)
        if rng is not None:
            self._rng = rng

    def reseed(self, seed: int) -> None:
        """Restart the caption and crop draws from ``seed``."""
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
