"""``pgr2m train tokenizer``: train a PGR²M (pose + residual codes) or CoMo (pose codes only) tokenizer."""

from __future__ import annotations

import argparse

from pgr2m.cli.train_args import add_training_arguments, print_training_result


def _run(args: argparse.Namespace) -> int:
    from pgr2m.training.tokenizer import train_tokenizer

    result = train_tokenizer(args.data, args.out, config=args.config, backend=args.backend, steps=args.steps,
                             seed=args.seed, resume=args.resume, batch_size=args.batch_size,
                             eval_every=args.eval_every, progress=not args.quiet, lr=args.lr,
                             root_weight=args.root_weight, init=args.init, balance=args.balance,
                             edge_tokens=args.edge_tokens, decoder_only=args.decoder_only)
    print_training_result(f"{args.backend} ({args.config})", result, "lowest val MPJPE")
    return 0


def register(cli) -> None:
    """Add ``pgr2m train tokenizer`` and its options to the command line."""
    p = cli.subcommand("train", "tokenizer", "train the pose-guided RVQ tokenizer (or the CoMo baseline)", _run)
    p.add_argument("--backend", default="pgr2m", choices=["pgr2m", "como"],
                   help="pgr2m: pose + residual codes; como: pose codes only (S = 0)")
    add_training_arguments(p, config_help="model + optimisation preset (default: small, about an hour on a "
                                          "2-core CPU)", eval_every=True)
    p.add_argument("--root-weight", type=float, metavar="W",
                   help="extra loss weight on the 4 root features (yaw and planar velocity, height), which say "
                        "where the body travels (default: the config's, 0 as in the paper)")
    p.add_argument("--init", help="a trained tokenizer run or checkpoint to start from (fine-tuning: its weights, "
                                  "a fresh optimiser and schedule; same --config and --backend)")
    p.add_argument("--balance", type=float, default=0.0, metavar="ALPHA",
                   help="draw the training windows class-balanced by their clips' action, weight n^-ALPHA "
                        "(0: uniform, the reference; 1: every action equally often)")
    p.add_argument("--edge-tokens", type=int, metavar="K",
                   help="decode with the first and last codes held K latent frames longer (then cut off), in "
                        "training and in use (default: the config's, 0 as in the paper: zero padding)")
    p.add_argument("--decoder-only", action="store_true",
                   help="train the decoder alone (needs --init): every motion keeps its codes, so the "
                        "Transformers trained on them stay valid")
