"""The options every ``pgr2m train ...`` command shares, and its closing summary (one definition for all four)."""

from __future__ import annotations

import argparse

__all__ = ["add_training_arguments", "print_training_result"]


def add_training_arguments(p: argparse.ArgumentParser, *, config_help: str, lr: bool = True,
                           eval_every: bool = False) -> None:
    """Add the options every trainer shares to ``p``.

    They are --data, --out, --config and the recipe overrides (--steps, --batch-size, [--lr], --seed,
    [--eval-every]), --resume and --quiet.
    """
    p.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout (e.g. from "
                                                 "'pgr2m data import-bvh'), with train/val splits")
    p.add_argument("--out", required=True, help="run folder: logs, curves.png, best/ and last/ checkpoints")
    p.add_argument("--config", default="small", choices=["paper", "small", "tiny"], help=config_help)
    p.add_argument("--steps", type=int, help="optimiser steps (default: the preset's); the learning-rate schedule "
                   "keeps its shape (decay at the same fractions of the run, warm-up at most a tenth)")
    p.add_argument("--batch-size", type=int, help="samples per step and process (default: the preset's)")
    if lr:
        p.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    p.add_argument("--seed", type=int, help="random seed (default: the preset's; 123 for paper and small)")
    if eval_every:
        p.add_argument("--eval-every", type=int, help="validation period in steps (default: the preset's)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def print_training_result(what: str, result, best: str) -> None:
    """Two lines: the final step with its validation (else training) metrics, and where the run's files are."""
    metrics = result.val_metrics or result.train_metrics
    print(f"trained {what} to step {result.step}"
          + (": " + ", ".join(f"{k} {v:.4g}" for k, v in metrics.items()) if metrics else ""))
    # no validation split (or no validation yet): no best/ — said, not named as if it were there
    kept = (f"{result.out / 'best'} ({best}), {result.out / 'last'}" if (result.out / "best").is_dir() else
            f"{result.out / 'last'} (no best/: the data has no validation split to select one on)")
    print(f"checkpoints: {kept}; logs: {result.out / 'train_log.csv'}, {result.out / 'curves.png'}")
