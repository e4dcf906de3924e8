"""What the Base and Refine Transformers train on: samples of text, pose codes and residual codes, and their draws.

:class:`TransformerSamples` gives each item's text prefix, the clip crop's pose codes taken every
``MODEL_STRIDE`` frames and (with a tokenizer) the frozen tokenizer's residual indices of that crop, with the
reference's token drop at the head or the tail; :func:`collate` pads a batch to its longest. :class:`Sampling`
says which samples are drawn and how often (long clips dropped or windowed, class balance by
:func:`caption_action`, caption word drops).

Shapes: L_c prefix length, D_text text width, T′ pose-code frames, P = 392 pose codes, S RVQ stages.
"""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import torch
from torch.utils.data import Dataset

from pgr2m.data.dataset import LONG_CLIPS, MotionDataset, TextMotionSamples
from pgr2m.errors import InputError
from pgr2m.model.text_encoder import TextEncoder, condition_prefix
from pgr2m.model.tokenizer import Tokenizer
from pgr2m.posecodes import MODEL_STRIDE, parse

__all__ = ["Sampling", "caption_action", "TransformerSamples", "collate"]


@dataclasses.dataclass(frozen=True)
class Sampling:
    """Which training samples the Transformers see, and how often.

    ``long_clips``: ``"drop"`` (the reference: clips of 200 frames or more are not samples) or ``"window"``
    (a random window of them, on the 4-frame grid, :class:`pgr2m.data.dataset.TextMotionSamples`);
    ``balance``: α in [0, 1], each sample drawn with weight n^-α, n the training samples of its caption's
    action (0: uniform, the reference); ``drop_forward``: the probability that a sample's caption loses its
    "forward" / "ahead", ``drop_style`` that a styled caption is replaced by a plain wording of its action
    (:class:`pgr2m.data.dataset.TextMotionSamples`; 0: never, the reference)."""

    long_clips: str = "drop"
    balance: float = 0.0
    drop_forward: float = 0.0
    drop_style: float = 0.0

    def __post_init__(self) -> None:
        if self.long_clips not in LONG_CLIPS:
            raise InputError(f"long_clips must be one of {', '.join(LONG_CLIPS)}; got {self.long_clips!r}")
        if not 0.0 <= self.balance <= 1.0:
            raise InputError(f"balance must be in [0, 1]; got {self.balance}")
        for name in ("drop_forward", "drop_style"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"{name} must be in [0, 1]; got {getattr(self, name)}")


def caption_action(text: str) -> str | None:
    """Return the action label of a caption (Bandai Namco captions: walk, walk-back, bye, …), else None."""
    from pgr2m.pipeline.vocabulary import caption_label

    label = caption_label(text)
    return label[0] if label else None


class TransformerSamples(Dataset):
    """Items for both Transformers: dict(text vectors/mask (L_c, D_text), pose (T′, 392), length, residual)."""

    def __init__(self, data: MotionDataset, encoder: TextEncoder, cond_len: int, use_keywords: bool,
                 max_tokens: int, tokenizer: Tokenizer | None, convention: str, seed: int,
                 norm: tuple[np.ndarray, np.ndarray] | None = None, long_clips: str = "drop",
                 drop_forward: float = 0.0, drop_style: float = 0.0):
        max_len = min(200, MODEL_STRIDE * max_tokens + 1)
        self.samples = TextMotionSamples(data, min_len=min(40, max_len - 1), max_len=max_len,
                                         unit=MODEL_STRIDE, seed=seed, long_clips=long_clips,
                                         drop_forward=drop_forward, drop_style=drop_style)
        self.data, self.encoder, self.tokenizer = data, encoder, tokenizer
        self.cond_len, self.use_keywords, self.convention = cond_len, use_keywords, convention
        # the tokenizer's own normalisation for its residual targets (the same stats when trained on this data)
        self._renorm = None
        if norm is not None and not (np.allclose(norm[0], data.mean) and np.allclose(norm[1], data.std)):
            self._renorm = (torch.from_numpy(data.mean), torch.from_numpy(data.std),
                            torch.from_numpy(np.asarray(norm[0], np.float32)),
                            torch.from_numpy(np.asarray(norm[1], np.float32)))
        self._rng = random.Random(seed + 1)
        self._codes: dict[str, np.ndarray] = {}
        self._residual: dict[tuple[str, int, int], torch.Tensor] = {}   # ≤ 12 crops per entry: cache them
        self._text: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        texts = sorted({c.text for e in self.samples.entries for c in e.captions})
        for i in range(0, len(texts), 64):                               # encode every caption once, batched
            chunk = texts[i: i + 64]
            p = condition_prefix(encoder, chunk, cond_len, use_tokens=not use_keywords)
            for k, t in enumerate(chunk):
                self._text[t] = (p.vectors[k], p.mask[k])

    def __len__(self) -> int:
        return len(self.samples)

    def reseed(self, seed: int) -> None:
        """Restart the crop / caption / token-drop draws (validation sees the same items every time)."""
        self.samples.reseed(seed)
        self._rng.seed(seed + 1)

    def codes(self, name: str) -> np.ndarray:
        """Return clip ``name``'s per-frame pose codes (T, P), parsed once."""
        if name not in self._codes:
            self._codes[name] = parse(self.data.joints(name), self.convention).multihot.numpy()
        return self._codes[name]

    def text(self, text: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Return a caption's prefix vectors (L_c, D_text) and mask (L_c,), encoded once."""
        if text not in self._text:
            p = condition_prefix(self.encoder, [text], self.cond_len, use_tokens=not self.use_keywords)
            self._text[text] = (p.vectors[0], p.mask[0])
        return self._text[text]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        item = self.samples[i]
        pose = torch.from_numpy(self.codes(item.name)[item.start: item.start + item.length: MODEL_STRIDE].copy())
        n = item.length // MODEL_STRIDE
        pose = pose[:n]
        head = 0
        if n > 1 and self._rng.random() < 1 / 3:      # drop one token at the head or the tail (official code)
            head = int(self._rng.random() < 0.5)
            pose = pose[1:] if head else pose[:-1]
            n -= 1
        vec, mask = self.text(item.text)
        out = {"cond": vec, "cond_mask": mask, "pose": pose.float(), "length": torch.tensor(n)}
        if self.tokenizer is not None:
            key = (item.name, item.start + head * MODEL_STRIDE, n)
            if key not in self._residual:
                motion = item.motion[head * MODEL_STRIDE: (head + n) * MODEL_STRIDE].float()
                if self._renorm is not None:
                    dm, ds, tm, ts = self._renorm
                    motion = (motion * ds + dm - tm) / ts
                codes = self.tokenizer.encode(motion.unsqueeze(0), pose[None].float())
                self._residual[key] = codes.residual_indices[0].cpu()
            out["residual"] = self._residual[key]
        return out


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack items into a batch, pose codes and residual indices padded to the longest (T′ rows)."""
    t = max(int(it["length"]) for it in items)
    out = {"cond": torch.stack([it["cond"] for it in items]),
           "cond_mask": torch.stack([it["cond_mask"] for it in items]),
           "length": torch.stack([it["length"] for it in items]),
           "pose": torch.stack([torch.nn.functional.pad(it["pose"], (0, 0, 0, t - it["pose"].shape[0]))
                                for it in items])}
    if "residual" in items[0]:
        out["residual"] = torch.stack([torch.nn.functional.pad(it["residual"], (0, t - it["residual"].shape[1]))
                                       for it in items])
    return out
