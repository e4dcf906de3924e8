"""``pgr2m train tokenizer``: train a PGR²M (pose + residual codes) or CoMo (pose codes only) tokenizer."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from ..tokenizer_training import train_tokenizer

    result = train_tokenizer(args.data, args.out, config=args.config, backend=args.backend, steps=args.steps,
                             seed=args.seed, resume=args.resume, batch_size=args.batch_size,
                             eval_every=args.eval_every, progress=not args.quiet)
    val = result.val_metrics
    print(f"trained {args.backend} ({args.config}) to step {result.step}: "
          + ", ".join(f"{k} {v:.4g}" for k, v in val.items()))
    print(f"checkpoints: {result.out / 'best'} (lowest val MPJPE), {result.out / 'last'}; "
          f"logs: {result.out / 'train_log.csv'}, {result.out / 'curves.png'}")
    return 0


def register(cli) -> None:
    p = cli.subcommand("train", "tokenizer", "train the pose-guided RVQ tokenizer (or the CoMo baseline)", _run)
    p.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout (train/val splits)")
    p.add_argument("--out", required=True, help="run folder: logs, curves.png, best/ and last/ checkpoints")
    p.add_argument("--config", default="small", choices=["paper", "small", "tiny"],
                   help="model + optimisation preset (default: small, about an hour on a 2-core CPU)")
    p.add_argument("--backend", default="pgr2m", choices=["pgr2m", "como"],
                   help="pgr2m: pose + residual codes; como: pose codes only (S = 0)")
    p.add_argument("--steps", type=int, help="optimiser steps (default: the preset's)")
    p.add_argument("--seed", type=int, help="random seed (default: the preset's, 123)")
    p.add_argument("--batch-size", type=int, help="windows per step and process (default: the preset's)")
    p.add_argument("--eval-every", type=int, help="validation period in steps (default: the preset's)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
