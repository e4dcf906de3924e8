"""A model's vocabulary built from its training split, and its known-prompt threshold calibrated.

:func:`build_vocabulary` reads a HumanML3D-layout split (``<split>.txt``, ``texts/<id>.txt``,
``new_joint_vecs/<id>.npy``), keeps the captions of the clips the text-to-motion Transformers train on, and
embeds them with the model's text encoder; labels and clip counts come from the Bandai Namco caption tables.
:func:`calibrate` sets the threshold that tells a known prompt from an unknown one, between held-back captions
and in-domain paraphrases (:data:`IN_DOMAIN_PARAPHRASES`) and out-of-domain prompts
(:data:`OUT_OF_DOMAIN_PROMPTS`), and records the table. ``pgr2m vocab build`` runs both.

Shapes: N captions, D_text the text encoder's width.
"""

from __future__ import annotations

import logging
import os
from collections import Counter
from pathlib import Path

import numpy as np

from pgr2m.data.captions import caption_label, parse_text_line
from pgr2m.errors import InputError
from pgr2m.model.text_encoder import TextEncoder
from pgr2m.pipeline.vocabulary import CalibrationRow, Vocabulary, embed_sentences

__all__ = ["build_vocabulary", "calibrate", "read_split_captions", "IN_DOMAIN_PARAPHRASES", "OUT_OF_DOMAIN_PROMPTS"]

log = logging.getLogger(__name__)

# Prompts for the calibration, written for it (not training captions). In-domain: other wordings of actions and
# styles the Bandai Namco data holds. Out-of-domain: actions it does not hold (HumanML3D's wider vocabulary).
IN_DOMAIN_PARAPHRASES: tuple[str, ...] = (
    "a person walks", "a man walks forward slowly", "someone walks backwards", "a person walks to the right",
    "a person walks and then turns left", "someone runs", "a person jogs happily", "a man sprints forward",
    "a person bows politely", "a person waves goodbye", "someone waves with the left hand",
    "a person raises both arms", "a man lifts the right hand up", "a person raises the left arm",
    "a person runs like an old man", "an exhausted person walks", "a tired person walks forward",
    "a person walks energetically", "a person walks in a masculine way", "a child walks playfully",
    "a person waves both hands in the air", "a person beckons someone over",
    "a person walks angrily", "a person runs like a giant", "someone walks in a feminine way",
)
OUT_OF_DOMAIN_PROMPTS: tuple[str, ...] = (
    "a person jumps forward", "a person sits down on a chair", "a person squats down", "a person turns around",
    "a person claps", "a person crawls on the floor", "a person does a cartwheel", "a person picks up a box",
    "a person walks in a circle", "a zombie walk", "a person climbs a ladder", "a person swims",
    "a person lies down on the ground", "a person throws a ball", "a person drinks from a cup",
    "a person does push ups", "a person stretches the arms", "a person stumbles and falls",
    "a person plays the guitar", "a person skips rope", "a person balances on one leg",
)


def read_split_captions(root: str | os.PathLike, split: str) -> dict[str, list[str]]:
    """Read the captions of a HumanML3D-layout split: clip id → caption texts (``texts/<id>.txt``)."""
    root = Path(root)
    ids_file = root / f"{split}.txt"
    if not ids_file.is_file():
        raise InputError(f"{ids_file}: split file not found (expected a HumanML3D-layout folder with "
                         f"{split}.txt and texts/)")
    out: dict[str, list[str]] = {}
    for clip in (ln.strip() for ln in ids_file.read_text(encoding="utf-8").splitlines()):
        if not clip:
            continue
        path = root / "texts" / f"{clip}.txt"
        if not path.is_file():
            continue
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
        try:
            out[clip] = [parse_text_line(ln, str(path)).text for ln in lines]
        except ValueError as exc:
            raise InputError(str(exc)) from None
    if not out:
        raise InputError(f"{ids_file}: no clip of the split has a texts/<id>.txt caption file")
    return out



def _trained_clips(root: Path, clips: list[str], min_frames: int, max_frames: int | None) -> set[str]:
    """List the clips the Transformers train on.

    The rule is ``min_frames ≤ T < max_frames`` (the training samples' rule,
    :class:`pgr2m.data.dataset.TextMotionSamples`; ``max_frames`` None: longer clips train as windows); T
    from ``new_joint_vecs/<id>.npy``."""
    keep = set()
    for clip in clips:
        path = root / "new_joint_vecs" / f"{clip}.npy"
        if not path.is_file():
            continue
        n = np.load(path, mmap_mode="r").shape[0]
        if min_frames <= n and (max_frames is None or n < max_frames):
            keep.add(clip)
    return keep


def build_vocabulary(root: str | os.PathLike, encoder: TextEncoder, split: str = "train",
                     min_frames: int = 40, max_frames: int | None = 200) -> Vocabulary:
    """Build the vocabulary of a HumanML3D-layout training split.

    It holds the distinct captions (case-insensitive) of the clips the text-to-motion Transformers trained
    on (``min_frames ≤ T < max_frames``, the training samples' rule: longer clips train only the tokenizer;
    ``max_frames`` None for Transformers trained on windows of the longer clips, ``--long-clips window``),
    embedded with ``encoder``; labels and clip counts from the Bandai Namco caption tables where captions
    match them."""
    root = Path(root)
    by_clip = read_split_captions(root, split)
    upto = "" if max_frames is None else f"-{max_frames - 1}"
    if (root / "new_joint_vecs").is_dir():
        trained = _trained_clips(root, list(by_clip), min_frames, max_frames)
        log.info("vocabulary: %d of %d %s clips are %d%s frames long", len(trained), len(by_clip), split,
                 min_frames, upto or "+")
        dropped = len(by_clip) - len(trained)
        by_clip = {k: v for k, v in by_clip.items() if k in trained}
    else:
        dropped = 0
    if not by_clip:
        raise InputError(f"{root}: no {split} clip is {min_frames}{upto or ' or more'} frames long")
    seen: dict[str, str] = {}
    action_clips: Counter[str] = Counter()
    pair_clips: Counter[str] = Counter()
    for caps in by_clip.values():
        labels = set()
        for c in caps:
            seen.setdefault(c.lower(), c)
            lab = caption_label(c)
            if lab:
                labels.add(lab)
        for a, s in labels:
            pair_clips[f"{a}|{s}"] += 1
        for a in {a for a, _ in labels}:
            action_clips[a] += 1
    captions = sorted(seen.values(), key=str.lower)
    log.info("vocabulary: %d distinct captions of %d %s clips", len(captions), len(by_clip), split)
    emb = embed_sentences(encoder, captions)
    return Vocabulary(captions, emb.astype(np.float16), dict(encoder.spec), 0.0,
                      action_clips=dict(action_clips), pair_clips=dict(pair_clips),
                      source={"data": root.name, "split": split, "clips": len(by_clip),
                              "frames": [min_frames, None if max_frames is None else max_frames - 1],
                              "clips_too_long_or_short": dropped})


def calibrate(vocab: Vocabulary, encoder: TextEncoder, groups_in: dict[str, list[str]],
              groups_out: dict[str, list[str]]) -> Vocabulary:
    """Set ``vocab.threshold`` between in-domain and out-of-domain prompts and record the table.

    The threshold maximises balanced accuracy: the mean over groups of the fraction it gets right (in-domain
    groups: called known; out-of-domain: called unknown), each group weighing the same whatever its size. It
    sits at the midpoint of two neighbouring similarities, so a clean separation puts it halfway across the gap.
    """
    def sims(texts: list[str]) -> np.ndarray:
        if not texts:
            return np.zeros(0, np.float32)
        q = embed_sentences(encoder, texts)
        return (q @ vocab.embeddings.astype(np.float32).T).max(1)                 # (B,) best cosine

    s_in = {g: sims(t) for g, t in groups_in.items()}
    s_out = {g: sims(t) for g, t in groups_out.items()}
    s_in = {g: v for g, v in s_in.items() if len(v)}
    s_out = {g: v for g, v in s_out.items() if len(v)}
    if not s_in or not s_out:
        raise InputError("calibration needs at least one in-domain and one out-of-domain prompt")
    cands = np.unique(np.concatenate([*s_in.values(), *s_out.values()]))
    best, best_t = -1.0, 0.0
    edges = np.concatenate([[cands[0] - 1e-3], cands, [cands[-1] + 1e-3]])
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        t = (lo + hi) / 2
        score = np.mean([(v >= t).mean() for v in s_in.values()] + [(v < t).mean() for v in s_out.values()])
        if score > best + 1e-9:
            best, best_t = score, float(t)
    vocab.threshold = round(best_t, 4)
    vocab.calibration = [CalibrationRow(g, len(v), float(v.min()), float(np.median(v)), float(v.max()),
                                        int((v >= vocab.threshold).sum()))
                         for g, v in [*s_in.items(), *s_out.items()]]
    log.info("vocabulary threshold %.3f (balanced accuracy %.3f)", vocab.threshold, best)
    return vocab
