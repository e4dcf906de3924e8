"""The ``--threads N`` option shared by the commands that generate (generate, edit, eval generation, recipe run)."""

from __future__ import annotations

import argparse

__all__ = ["add_threads_argument"]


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
