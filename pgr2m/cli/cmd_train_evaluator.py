"""``pgr2m train evaluator``: the text–motion matching evaluator of Guo et al. on a HumanML3D-layout folder.

    pgr2m train evaluator --data DIR --config small --out RUN

The text side reads the default text encoder's token features (MiniLM; ``--text-encoder glove:PATH`` for
GloVe-300 + POS as the reference). ``RUN/best`` (best validation R-precision top-1) is what
``pgr2m eval generation --evaluator RUN`` uses.
"""

from __future__ import annotations

import argparse

from pgr2m.cli.train_args import add_training_arguments, print_training_result


def _run(args: argparse.Namespace) -> int:
    from pgr2m.training.evaluator import train_evaluator

    result = train_evaluator(args.data, args.out, config=args.config, text_encoder=args.text_encoder,
                             steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                             resume=args.resume, progress=not args.quiet)
    print_training_result(f"the evaluator ({args.config})", result, "best val R-precision top-1")
    return 0


def register(cli) -> None:
    """Add ``pgr2m train evaluator`` and its options to the command line."""
    p = cli.subcommand("train", "evaluator", "train the text-motion matching evaluator (FID, R-precision…)", _run)
    p.add_argument("--text-encoder", default="default",
                   help="default (MiniLM token features; tiny: hashed), minilm, hashed[:DIM], clip:PATH, glove:PATH")
    add_training_arguments(p, config_help="model + optimisation preset (default: small)")
