"""``pgr2m train base|refine``: the Base and Refine Transformers on a HumanML3D-layout folder.

    pgr2m train base   --data DIR --tokenizer RUN            --config small --out RUN_BASE
    pgr2m train refine --data DIR --tokenizer RUN --base RUN_BASE --config small --out RUN_REFINE

Samples follow the official rules (:class:`pgr2m.data.dataset.TextMotionSamples`: 40 ≤ T < 200 frames, sub-span
captions, crops to a multiple of 4); pose codes are parsed from the clip's joints and taken at frames
s, s+4, … of the crop; the refine targets are the frozen tokenizer's residual indices of that crop (eval mode,
architecture.md §10.2 default). The generic loop (:func:`pgr2m.training.loop.train`) gives progress, logs, plots,
last/best checkpoints, ``--resume``, ``--seed`` and torchrun. A run records what ``pgr2m generate`` needs:
the tokenizer (and base) run, the text encoder, the feature mean/std.

Kept from the reference: with probability 1/3 one token (and its 4 frames) is dropped at the head or the
tail. Not reproduced: the keyword slots (captions only; the data has no keywords). The corruption schedule
is p = max(0.1, 0.99^step) (the reference's extra 0.99 every 200 iterations is a documented bug).

Ours: ``train base --cond-drop P`` replaces each sample's text prefix by the null condition with probability P
(default 0, as the reference), for classifier-free guidance at sampling (``generate --guidance``).
"""

from __future__ import annotations

import argparse

from pgr2m.cli.train_args import add_training_arguments


def run(args: argparse.Namespace) -> int:
    from pgr2m.cli.train_transformers import run as train_run

    return train_run(args)


def register(cli) -> None:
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
                           help="probability of training a sample without its text, so that 'generate "
                                "--guidance' can use classifier-free guidance (default 0: off, as the paper)")
        add_training_arguments(p, config_help="model size and recipe (default small: about an hour on a 2-core CPU)")
