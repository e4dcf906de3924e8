"""Load a tokenizer or an evaluator from whatever folder a user names.

That is a pgr2m checkpoint or run, or the official release's files.

:mod:`pgr2m.model` and :mod:`pgr2m.evaluation` read only pgr2m checkpoints; the official formats are this
package's business, so the dependency runs one way (interop → model, evaluation), never back.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import Evaluator
from pgr2m.model.checkpoint import is_checkpoint, resolve_run
from pgr2m.model.tokenizer import Tokenizer

__all__ = ["is_official_tokenizer", "resolve_tokenizer_run", "load_tokenizer", "load_evaluator"]

OFFICIAL_TOKENIZER_FILE = "net_best_fid.pth"


def is_official_tokenizer(folder: str | os.PathLike) -> bool:
    """Tell whether ``folder`` is an official PGR²M tokenizer bundle (``net_best_fid.pth`` + ``arguments.yaml``)."""
    folder = Path(folder)
    return (folder / OFFICIAL_TOKENIZER_FILE).is_file() and not is_checkpoint(folder)


def resolve_tokenizer_run(run: str | os.PathLike) -> Path:
    """:func:`pgr2m.model.checkpoint.resolve_run` (a checkpoint, or a run's best/last), or an official bundle."""
    run = Path(run)
    if is_official_tokenizer(run):
        return run
    try:
        return resolve_run(run)
    except InputError:
        raise InputError(f"{run}: no tokenizer checkpoint here (expected RUN/best, RUN/last, a checkpoint folder "
                         f"or an official bundle with {OFFICIAL_TOKENIZER_FILE})") from None


def load_tokenizer(folder: str | os.PathLike, map_location: str | torch.device = "cpu") -> Tokenizer:
    """Load a pgr2m tokenizer checkpoint or run, or an official bundle, in eval mode."""
    folder = resolve_tokenizer_run(folder)
    if is_official_tokenizer(folder):
        from pgr2m.interop.official_tokenizer import load_official_tokenizer

        return load_official_tokenizer(folder, map_location=map_location)
    return Tokenizer.from_checkpoint(folder, map_location)


def load_evaluator(path: str | os.PathLike, map_location: str = "cpu", glove: str | os.PathLike | None = None,
                   meta: str | os.PathLike | None = None) -> Evaluator:
    """Load a ``pgr2m train evaluator`` run or checkpoint, or Guo et al.'s released evaluator.

    The released one is ``finest.tar`` (a file, or a folder holding ``text_mot_match/model/finest.tar``) with
    ``glove`` and ``meta`` (the folder with mean.npy / std.npy).
    """
    from pgr2m.interop.official_evaluator import find_official, load_official_evaluator

    p = Path(path)
    if any(is_checkpoint(q) for q in (p, p / "best", p / "last")):
        return Evaluator.load(p, map_location=map_location, glove=glove)
    official = find_official(p)
    if official is None:
        raise InputError(f"{p}: not an evaluator run or checkpoint (no best/ or last/) nor an official finest.tar")
    if glove is None or meta is None:
        raise InputError("an official evaluator needs --glove (GloVe folder) and --meta (mean.npy/std.npy)")
    return load_official_evaluator(official, glove, meta, map_location)
