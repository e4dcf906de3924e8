"""``pgr2m train base|refine``: the Base and Refine Transformers (:mod:`pgr2m.training.transformers`).

Usage::

    pgr2m train base   --data DIR --tokenizer RUN            --config small --out RUN_BASE
    pgr2m train refine --data DIR --tokenizer RUN --base RUN_BASE --config small --out RUN_REFINE

Fine-tuning a trained pair on other sampling rules (``--init``: its weights, a fresh schedule)::

    pgr2m train base --data DIR --tokenizer TOK --init OLD_BASE --long-clips window --balance 0.7 \
        --steps 2000 --lr 1e-4 --out RUN_BASE
"""

from __future__ import annotations

import argparse

from pgr2m.cli.train_args import add_training_arguments, print_training_result
from pgr2m.errors import InputError


def run(args: argparse.Namespace) -> int:
    """Run ``pgr2m train base`` or ``train refine`` with the parsed ``args``; return the exit status."""
    from pgr2m.training.transformer_samples import Sampling
    from pgr2m.training.transformers import train_base, train_refine

    kind = args.subcommand
    common = dict(config=args.config, steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                  resume=args.resume, progress=not args.quiet, init=args.init,
                  sampling=Sampling(long_clips=args.long_clips, balance=args.balance,
                                    drop_forward=args.drop_forward, drop_style=args.drop_style))
    if not 0.0 <= args.cond_drop < 1.0:
        raise InputError(f"--cond-drop must be in [0, 1); got {args.cond_drop}")
    if kind == "base":
        result = train_base(args.data, args.tokenizer, args.out, text_encoder=args.text_encoder,
                            cond_drop=args.cond_drop, **common)
    else:
        if not args.base:
            raise InputError("train refine needs --base RUN (the trained base Transformer)")
        result = train_refine(args.data, args.tokenizer, args.base, args.out, cond_drop=args.cond_drop, **common)
    print_training_result(f"the {kind} Transformer ({args.config})", result,
                          "lowest val loss" if result.best is not None else "last step")
    return 0


def register(cli) -> None:
    """Add ``pgr2m train base`` and ``pgr2m train refine`` and their options to the command line."""
    for kind, help_ in (("base", "train the Base Transformer (text → pose codes)"),
                        ("refine", "train the Refine Transformer (pose codes → residual codes)")):
        p = cli.subcommand("train", kind, help_, run)
        p.add_argument("--tokenizer", required=True, help="trained tokenizer run or checkpoint folder")
        if kind == "refine":
            p.add_argument("--base", required=True, help="trained base Transformer run ('pgr2m train base')")
        else:
            p.add_argument("--text-encoder", default="default",
                           help="minilm (default), hashed[:DIM] (no weights; tests) or clip:PATH (local CLIP)")
        p.add_argument("--cond-drop", type=float, default=0.0,
                       help="probability of training a sample without its text, so that generation can use "
                            "classifier-free guidance (default 0: off, as the paper)")
        p.add_argument("--init", help=f"a trained {kind} run or checkpoint to start from (fine-tuning: its weights, a "
                                      "fresh optimiser and learning-rate schedule; same --config)")
        p.add_argument("--long-clips", choices=["drop", "window"], default="drop",
                       help="clips of 200 frames or more: drop them (default, the paper's rule) or train on "
                            "random windows of them")
        p.add_argument("--balance", type=float, default=0.0, metavar="ALPHA",
                       help="class-balanced sampling: draw each sample with weight n^-ALPHA, n the training "
                            "samples of its caption's action (0 = uniform, default; 1 = every action equally)")
        p.add_argument("--drop-forward", type=float, default=0.0, metavar="P",
                       help="probability that a sample's caption is trained without 'forward' / 'ahead' (people "
                            "write a forward walk as 'walks'; default 0)")
        p.add_argument("--drop-style", type=float, default=0.0, metavar="P",
                       help="probability that a styled caption ('walks to the left energetically') is trained as a "
                            "plain wording of its action ('walks to the left'; default 0)")
        add_training_arguments(p, config_help="model size and recipe (default small: about an hour on a 2-core CPU)")
