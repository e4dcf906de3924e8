"""Loaders for the HumanML3D / KIT-ML directory layout (and datasets imported into it by ``pgr2m data import-bvh``).

* :class:`MotionDataset` — one split: clip ids, features, joints, captions, and the normalisation statistics
  (``meta/mean.npy``/``meta/std.npy`` when present, the normalisation PGR²M's models use; else Mean.npy/Std.npy).
* :class:`TokenizerWindows` — 64-frame windows for tokenizer training (paper Sec. IV: random start, as the code),
  with the pose codes of frames s, s+4, …, s+60 (16 × 392).
* :class:`TextMotionSamples` — (text, motion, length) items for the Transformers with the official length rules:
  40 ≤ T < 200 frames, sub-span captions as extra items, lengths cropped to a multiple of 4 (official code);
  optionally (``long_clips="window"``, ours) a random window of each longer clip instead of dropping it, and
  :meth:`TextMotionSamples.balance_weights` for class-balanced sampling by the captions' action labels.

Missing files, a wrong feature width and NaNs raise :class:`~pgr2m.errors.InputError` naming the file.

Torch is imported only where an item is built (``__getitem__``): reading a folder (``pgr2m data info``) loads no
torch. The two sample sets are map-style datasets (``__len__`` + ``__getitem__``), which is all
``torch.utils.data.DataLoader`` needs.
"""

from __future__ import annotations

import os
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from pgr2m.data.captions import Caption, parse_text_line, without_forward, without_style
from pgr2m.errors import InputError

if TYPE_CHECKING:
    import torch

__all__ = ["MotionDataset", "TokenizerWindows", "TextMotionSamples", "TextMotionItem", "SPLITS", "LONG_CLIPS",
           "class_balance_weights"]

SPLITS = ("train", "val", "test", "all")


def class_balance_weights(captions: Sequence[Sequence[Caption]], alpha: float,
                          label: Callable[[str], str | None]) -> np.ndarray:
    """Return sampling weights (N,) that balance N items' classes, item i having the captions ``captions[i]``.

    Each item weighs n_c^-alpha, n_c the number of items of its class c (alpha 0: uniform, as without
    weights; 1: every class drawn equally often). ``label(caption text)`` gives a caption's class (e.g. its
    action) or None; an item's class is its captions' one label, and items whose captions have none or several
    labels form one class together. Normalised to sum to N."""
    if not 0.0 <= alpha <= 1.0:
        raise InputError(f"balance alpha must be in [0, 1]; got {alpha}")
    classes = []
    for caps in captions:
        labels = {label(c.text) for c in caps} - {None}
        classes.append(labels.pop() if len(labels) == 1 else None)
    counts: dict[str | None, int] = {}
    for c in classes:
        counts[c] = counts.get(c, 0) + 1
    w = np.array([counts[c] ** -alpha for c in classes], np.float64)
    return w * (len(w) / w.sum())


def _load_npy(path: Path, what: str) -> np.ndarray:
    if not path.exists():
        raise InputError(f"{path}: missing {what}")
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise InputError(f"{path}: cannot read {what} ({exc})") from exc
    return arr


class MotionDataset:
    """One split of a HumanML3D-layout folder. Feature width F is checked against ``feature_dim`` (263 or 251)."""

    def __init__(self, root: str | os.PathLike, split: str = "train", feature_dim: int | None = None,
                 min_frames: int = 1, cache: bool = True) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(f"{self.root}: dataset folder does not exist")
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
        split_file = self.root / f"{split}.txt"
        if not split_file.exists():
            raise InputError(f"{split_file}: missing split file (a HumanML3D folder has train.txt, val.txt, "
                             "test.txt); was the import finished?")
        names = [ln.strip() for ln in split_file.read_text().splitlines() if ln.strip()]
        meta_mean, meta_std = self.root / "meta" / "mean.npy", self.root / "meta" / "std.npy"
        if meta_mean.exists() and meta_std.exists():
            self.mean, self.std = _load_npy(meta_mean, "mean"), _load_npy(meta_std, "std")
            self.normalisation = "meta"
        else:
            self.mean, self.std = _load_npy(self.root / "Mean.npy", "Mean"), _load_npy(self.root / "Std.npy", "Std")
            self.normalisation = "humanml3d"
        self.mean = self.mean.astype(np.float32)
        self.std = self.std.astype(np.float32)
        self.feature_dim = int(feature_dim or self.mean.shape[-1])
        if self.feature_dim not in (263, 251):
            raise InputError(f"{self.root}: feature width {self.feature_dim}; expected 263 (HumanML3D) or 251 "
                             "(KIT-ML)")
        if self.mean.shape != (self.feature_dim,) or self.std.shape != (self.feature_dim,):
            raise InputError(f"{self.root}: mean/std have shapes {self.mean.shape}/{self.std.shape}; expected "
                             f"({self.feature_dim},)")
        if (self.std <= 0).any() or not np.isfinite(self.std).all():
            raise InputError(f"{self.root}: std has zero, negative or non-finite entries")
        self._cache = cache
        self._features: dict[str, np.ndarray] = {}
        self.names = [n for n in names if self._length(n) >= min_frames] if min_frames > 1 else names
        self.split = split

    # ------------------------------------------------------------------ per clip
    def _length(self, name: str) -> int:
        return int(self.features(name).shape[0])

    def features(self, name: str) -> np.ndarray:
        """Raw (un-normalised) features (T, F) float32."""
        if name in self._features:
            return self._features[name]
        path = self.root / "new_joint_vecs" / f"{name}.npy"
        arr = _load_npy(path, "motion features")
        if arr.ndim != 2 or arr.shape[1] != self.feature_dim:
            raise InputError(f"{path}: features have shape {arr.shape}; expected (T, {self.feature_dim})")
        if not np.isfinite(arr).all():
            raise InputError(f"{path}: features contain NaN or inf")
        arr = arr.astype(np.float32)
        if self._cache:
            self._features[name] = arr
        return arr

    def normalised(self, name: str) -> np.ndarray:
        """Return clip ``name``'s features (T, F), normalised with the split's mean and std."""
        return (self.features(name) - self.mean) / self.std

    def joints(self, name: str) -> np.ndarray:
        """Return clip ``name``'s joints (T, J, 3) from ``new_joints``."""
        path = self.root / "new_joints" / f"{name}.npy"
        arr = _load_npy(path, "joints")
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise InputError(f"{path}: joints have shape {arr.shape}; expected (T, J, 3)")
        return arr.astype(np.float32)

    def captions(self, name: str) -> list[Caption]:
        """Return clip ``name``'s captions from ``texts``."""
        path = self.root / "texts" / f"{name}.txt"
        if not path.exists():
            raise InputError(f"{path}: missing captions")
        out = []
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if line.strip():
                try:
                    out.append(parse_text_line(line, f"{path}:{k}"))
                except ValueError as exc:
                    raise InputError(str(exc)) from None
        if not out:
            raise InputError(f"{path}: no captions")
        return out

    def __len__(self) -> int:
        return len(self.names)

    def lengths(self) -> np.ndarray:
        """Return every clip's frame count, in split order."""
        return np.array([self._length(n) for n in self.names])


class TokenizerWindows:
    """Windows for tokenizer training: (motion (W, F) normalised float32, pose codes (W/4, P) float32).

    ``pose_codes(joints (T, 22, 3)) -> (T, P)`` is the parser (frame-rate codes); its output per clip is cached.
    Windows start uniformly at random (official code); clips shorter than the window are skipped. With
    ``seed=None`` the starts come from the global torch RNG, which training checkpoints, so a resumed run sees the
    same windows as an uninterrupted one; with a seed they come from a private generator (fixed validation).
    """

    def __init__(self, dataset: MotionDataset, pose_codes: Callable[[np.ndarray], np.ndarray], window: int = 64,
                 unit: int = 4, seed: int | None = 0) -> None:
        if window % unit:
            raise InputError(f"window {window} must be a multiple of {unit}")
        self.ds = dataset
        self.window = window
        self.unit = unit
        self.names = [n for n in dataset.names if dataset.features(n).shape[0] >= window]
        if not self.names:
            raise InputError(f"{dataset.root} ({dataset.split}): no clip has {window} frames or more")
        self._codes = lru_cache(maxsize=None)(lambda n: np.asarray(pose_codes(dataset.joints(n)), np.float32))
        self._rng = random.Random(seed) if seed is not None else None

    def __len__(self) -> int:
        return len(self.names)

    def reseed(self, seed: int) -> None:
        """Restart the window-start draws (so validation sees the same windows every time)."""
        self._rng = random.Random(seed)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        import torch

        name = self.names[i]
        feats = self.ds.normalised(name)
        codes = self._codes(name)
        hi = feats.shape[0] - self.window
        start = self._rng.randint(0, hi) if self._rng is not None else int(torch.randint(0, hi + 1, ()))
        motion = feats[start : start + self.window]
        pose = codes[start : start + self.window : self.unit]  # frames s, s+4, …  (W/4, P)
        return torch.from_numpy(np.ascontiguousarray(motion)), torch.from_numpy(np.ascontiguousarray(pose))


class TextMotionItem(NamedTuple):
    """One sample for the Transformers: a caption and a normalised crop of its motion."""

    text: str
    motion: torch.Tensor  # (T, F) normalised, T a multiple of 4
    length: int
    name: str
    start: int  # first frame of the crop within the clip


@dataclass(frozen=True)
class _Entry:
    name: str
    start: int
    stop: int
    captions: tuple[Caption, ...]
    window: bool = False   # longer than the samples' maximum: each item is a random window of it


LONG_CLIPS = ("drop", "window")


class TextMotionSamples:
    """Samples of (text, motion, length), drawn by the official rules.

    The rules: min_len ≤ T < max_len, sub-span captions as separate entries (frames int(start·fps) …
    int(end·fps)), one random caption per item, the length cropped to a multiple of ``unit`` at a random
    offset.

    ``long_clips``: what happens to a clip (or captioned span) of ``max_len`` frames or more: ``"drop"`` (the
    official rule) or ``"window"`` (ours): each draw of it is a window of a random length on the ``unit`` grid
    in [min_len, max_len) starting at a random multiple of ``unit``, with the clip's caption — a long clip of
    one action (the 13–15 s elderly walks of Bandai Namco) then trains the Transformers as its short pieces.

    ``drop_forward``: the probability that a drawn caption is replaced by its wording without "forward" / "ahead"
    (:func:`pgr2m.data.captions.without_forward`; ours): every Bandai Namco walk says where it goes, people write
    "a person walks like an elderly person". ``drop_style``: the probability that a drawn styled Bandai Namco
    caption is replaced by one of its content's plain wordings (:func:`pgr2m.data.captions.without_style`; ours):
    "a person walks to the left" then stands for left walks of every style, as people write it, not for the one
    normal-style clip. 0 (the default for both) draws exactly as without them."""

    def __init__(self, dataset: MotionDataset, min_len: int = 40, max_len: int = 200, unit: int = 4,
                 fps: float = 20.0, seed: int = 0, long_clips: str = "drop", drop_forward: float = 0.0,
                 drop_style: float = 0.0) -> None:
        if long_clips not in LONG_CLIPS:
            raise InputError(f"long_clips must be one of {', '.join(LONG_CLIPS)}; got {long_clips!r}")
        for name, p in (("drop_forward", drop_forward), ("drop_style", drop_style)):
            if not 0.0 <= p <= 1.0:
                raise InputError(f"{name} must be in [0, 1]; got {p}")
        self.drop_forward = float(drop_forward)
        self.drop_style = float(drop_style)
        self.ds = dataset
        self.unit = unit
        self.long_clips = long_clips
        # the window lengths: multiples of the unit in [min_len, max_len)
        self.window_lengths = (-(-min_len // unit) * unit, (max_len - 1) // unit * unit)
        self._rng = random.Random(seed)
        entries: list[_Entry] = []
        windows = long_clips == "window" and self.window_lengths[0] <= self.window_lengths[1]

        def keep(name: str, a: int, b: int, caps: tuple[Caption, ...]) -> None:
            if min_len <= b - a < max_len:
                entries.append(_Entry(name, a, b, caps))
            elif windows and b - a >= max_len:
                entries.append(_Entry(name, a, b, caps, window=True))

        for name in dataset.names:
            n = dataset.features(name).shape[0]
            whole, spans = [], []
            for c in dataset.captions(name):
                (spans if (c.start_s or c.end_s) else whole).append(c)
            if whole:
                keep(name, 0, n, tuple(whole))
            for c in spans:
                a, b = int(c.start_s * fps), int(c.end_s * fps)
                keep(name, a, min(b, n), (c,))
        if not entries:
            raise InputError(f"{dataset.root} ({dataset.split}): no clip between {min_len} and {max_len} frames")
        self.entries = entries

    def __len__(self) -> int:
        return len(self.entries)

    def reseed(self, seed: int) -> None:
        """Restart the caption and crop draws (so validation sees the same items every time)."""
        self._rng.seed(seed)

    def balance_weights(self, alpha: float, label: Callable[[str], str | None]) -> np.ndarray:
        """Return sampling weights (N,) that balance the entries' classes.

        Each entry weighs n_c^-alpha, n_c the number of entries of its class c (alpha 0: uniform, as
        without weights; 1: every class drawn equally often). ``label(caption text)`` gives a caption's
        class (e.g. its action) or None; an entry's class is its captions' one label, and entries whose
        captions have none or several labels form one class together. Normalised to sum to N."""
        return class_balance_weights([e.captions for e in self.entries], alpha, label)

    def __getitem__(self, i: int) -> TextMotionItem:
        import torch

        e = self.entries[i]
        caption = self._rng.choice(e.captions)
        if self.drop_style > 0 and self._rng.random() < self.drop_style:
            plain = without_style(caption.text)
            caption = self._rng.choice(plain) if plain else caption
        if self.drop_forward > 0 and self._rng.random() < self.drop_forward:
            caption = without_forward(caption) or caption
        span = e.stop - e.start
        if e.window:
            lo, hi = self.window_lengths
            length = self._rng.randint(lo // self.unit, hi // self.unit) * self.unit
            offset = self._rng.randint(0, (span - length) // self.unit) * self.unit
        else:
            length = span // self.unit * self.unit
            offset = self._rng.randint(0, span - length)
        start = e.start + offset
        feats = self.ds.normalised(e.name)[start : start + length]
        return TextMotionItem(caption.text, torch.from_numpy(np.ascontiguousarray(feats)), length, e.name, start)
