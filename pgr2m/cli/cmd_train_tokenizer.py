"""``pgr2m train tokenizer``: train a PGR²M (pose + residual codes) or CoMo (pose codes only) tokenizer."""

from __future__ import annotations

import argparse

from pgr2m.cli.train_args import add_training_arguments, print_training_result


def _run(args: argparse.Namespace) -> int:
    from pgr2m.training.tokenizer import train_tokenizer

    result = train_tokenizer(args.data, args.out, config=args.config, backend=args.backend, steps=args.steps,
                             seed=args.seed, resume=args.resume, batch_size=args.batch_size,
                             eval_every=args.eval_every, progress=not args.quiet)
    print_training_result(f"{args.backend} ({args.config})", result, "lowest val MPJPE")
    return 0


def register(cli) -> None:
    """Add ``pgr2m train tokenizer`` and its options to the command line."""
    p = cli.subcommand("train", "tokenizer", "train the pose-guided RVQ tokenizer (or the CoMo baseline)", _run)
    p.add_argument("--backend", default="pgr2m", choices=["pgr2m", "como"],
                   help="pgr2m: pose + residual codes; como: pose codes only (S = 0)")
    add_training_arguments(p, config_help="model + optimisation preset (default: small, about an hour on a "
                                          "2-core CPU)", lr=False, eval_every=True)
