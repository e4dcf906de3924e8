"""The ``pgr2m`` command line: a thin layer over the library.

Subcommands live in ``pgr2m/cli/cmd_*.py``; each module defines ``register(cli)`` and adds its parsers through
:class:`CLI`. A user's mistake (:class:`pgr2m.errors.PGR2MError`, a missing file) exits with status 2 and one line
on stderr; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Callable, Sequence

from pgr2m.errors import PGR2MError

__all__ = ["CLI", "main"]

# top-level commands, in the order --help lists them; groups have their own sub-commands
_TOP = {
    "demo": "the main job: generate, export USD/BVH/GLB and render comparisons into one folder",
    "generate": "text → motion with a trained model",
    "edit": "edit a motion's pose codes over a span of frames",
    "vocab": "what a model knows: its actions × styles, and how close a prompt is to them",
    "export": "write a motion as USD (.usda/.usdc/.usdz), BVH or glTF (.glb/.gltf)",
    "render": "render motions to MP4, GIF or PNG",
    "recipe": "run declarative batch recipes (figures, galleries)",
    "cleanup": "plant the feet on a floor and remove jitter (any motion file)",
    "posecodes": "parse a motion into its 70 pose categories / 392 pose codes",
    "train": "train the tokenizer and the Transformers",
    "eval": "evaluate tokenizers and generation",
    "data": "import and inspect datasets",
}
_GROUPS = {"train", "eval", "data", "recipe"}


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, status 2
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class CLI:
    """Registry handed to each ``cmd_*`` module's ``register``."""

    def __init__(self) -> None:
        self.parser = _ArgumentParser(prog="pgr2m", description="PGR2M: text to character animation, offline.")
        self.parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
        self._top = self.parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_ArgumentParser)
        self._parsers: dict[str, argparse.ArgumentParser] = {}
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def _top_parser(self, name: str) -> argparse.ArgumentParser:
        if name not in self._parsers:
            p = self._top.add_parser(name, help=_TOP.get(name, ""), description=_TOP.get(name, ""))
            self._parsers[name] = p
            if name in _GROUPS:
                self._groups[name] = p.add_subparsers(dest="subcommand", metavar="SUBCOMMAND",
                                                      parser_class=_ArgumentParser)
                p.set_defaults(func=lambda args, _p=p: _p.error("a sub-command is required"))
        return self._parsers[name]

    def command(self, name: str, func: Callable[[argparse.Namespace], int | None]) -> argparse.ArgumentParser:
        """The parser of a top-level command; ``func(args)`` runs it."""
        if name in _GROUPS:
            raise ValueError(f"{name} is a group; use CLI.subcommand")
        p = self._top_parser(name)
        p.set_defaults(func=func)
        return p

    def subcommand(self, group: str, name: str, help: str,
                   func: Callable[[argparse.Namespace], int | None]) -> argparse.ArgumentParser:
        self._top_parser(group)
        p = self._groups[group].add_parser(name, help=help, description=help)
        p.set_defaults(func=func)
        return p


def _build() -> CLI:
    cli = CLI()
    package = importlib.import_module(__name__)
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(cli)
    return cli


def main(argv: Sequence[str] | None = None) -> int:
    cli = _build()
    args = cli.parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        cli.parser.print_help(sys.stderr)
        return 2
    try:
        rc = func(args)
    except PGR2MError as exc:
        print(f"pgr2m: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"pgr2m: error: {exc.filename or exc}: no such file or folder", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pgr2m: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)
