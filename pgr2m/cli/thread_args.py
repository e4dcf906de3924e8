"""The ``--threads N`` and ``--precision`` options shared by the commands that generate.

Those are generate, edit, eval generation and recipe run.
"""

from __future__ import annotations

import argparse

__all__ = ["add_threads_argument", "add_precision_argument"]

PRECISION_CHOICES = ("fp32", "int8")   # pgr2m.pipeline.generate.PRECISIONS (not imported: keeps the CLI light)


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of threads ≥ 1; got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of threads ≥ 1; got {n}")
    return n


def add_threads_argument(p: argparse.ArgumentParser) -> None:
    """Add ``--threads N`` (CPU threads of every generation stage) to ``p``."""
    p.add_argument("--threads", type=_count, default=None, metavar="N",
                   help="CPU threads for every generation stage, at most the cores (default: chosen per stage "
                        "from the work and the idle cores)")


def add_precision_argument(p: argparse.ArgumentParser, default: str | None = "fp32") -> None:
    """Add ``--precision {fp32,int8}`` (the base and refine Transformers' weights) to ``p``."""
    p.add_argument("--precision", choices=PRECISION_CHOICES, default=default,
                   help="weights of the base and refine Transformers: fp32 (exact"
                        + (", the default" if default == "fp32" else "") + ") or int8 (dynamic int8 Linears, "
                        "faster on CPU; the text encoder and decoder stay fp32)"
                        + ("" if default else " (default: the recipe's 'precision', else fp32)"))
