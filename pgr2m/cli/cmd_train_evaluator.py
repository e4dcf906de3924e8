"""``pgr2m train evaluator``: the text–motion matching evaluator of Guo et al. on a HumanML3D-layout folder.

    pgr2m train evaluator --data DIR --config small --out RUN

The text side reads the default text encoder's token features (MiniLM; ``--text-encoder glove:PATH`` for
GloVe-300 + POS as the reference). ``RUN/best`` (best validation R-precision top-1) is what
``pgr2m eval generation --evaluator RUN`` uses.
"""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from ..evaluator_training import train_evaluator

    result = train_evaluator(args.data, args.out, config=args.config, text_encoder=args.text_encoder,
                             steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                             resume=args.resume, progress=not args.quiet)
    val = result.val_metrics
    print(f"trained the evaluator ({args.config}) to step {result.step}"
          + (": " + ", ".join(f"{k} {v:.4g}" for k, v in val.items()) if val else ""))
    print(f"checkpoints: {result.out / 'best'} (best val R-precision top-1), {result.out / 'last'}; "
          f"logs: {result.out / 'train_log.csv'}, {result.out / 'curves.png'}")
    return 0


def register(cli) -> None:
    p = cli.subcommand("train", "evaluator", "train the text-motion matching evaluator (FID, R-precision…)", _run)
    p.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout (train/val splits)")
    p.add_argument("--out", required=True, help="run folder: logs, curves.png, best/ and last/ checkpoints")
    p.add_argument("--config", default="small", choices=["paper", "small", "tiny"],
                   help="model + optimisation preset (default: small)")
    p.add_argument("--text-encoder", default="default",
                   help="default (MiniLM token features; tiny: hashed), minilm, hashed[:DIM], clip:PATH, glove:PATH")
    p.add_argument("--steps", type=int, help="optimiser steps (default: the preset's)")
    p.add_argument("--batch-size", type=int, help="pairs per step (default: the preset's, 32)")
    p.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    p.add_argument("--seed", type=int, help="random seed (default: the preset's)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
