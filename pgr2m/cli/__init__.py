"""The ``pgr2m`` command line: a thin layer over the library.

Subcommands live in ``pgr2m/cli/cmd_*.py``; each module defines ``register(cli)`` and adds its parsers through
:class:`CLI`. A user's mistake (:class:`pgr2m.errors.PGR2MError`, a missing or unreadable file, a value out of
range) exits
with status 2 and one line on stderr naming the input, what was wrong and what was expected. Anything else is a
bug: one line saying so (status 1), and ``--debug`` shows its traceback. Ctrl-C exits 130; a closed pipe
(``pgr2m ... | head``) ends quietly.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import os
import pkgutil
import re
import sys
import traceback
from collections.abc import Callable, Sequence

from pgr2m.errors import PGR2MError

__all__ = ["CLI", "main", "entry"]

# top-level commands, in the order --help lists them; groups have their own sub-commands
_TOP = {
    "demo": "the main job: generate, export USD/BVH/GLB and render comparisons into one folder",
    "generate": "text → motion with a trained model",
    "edit": "edit a motion's pose codes over a span of frames",
    "vocab": "what a model knows: its actions × styles, and how close a prompt is to them",
    "export": "write a motion as USD (.usda/.usdc/.usdz), BVH, glTF (.glb/.gltf) or FBX",
    "retarget": "put a motion on your own character (.glb/.gltf, .fbx, .usd*, .bvh) and write it",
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
        self.parser.add_argument("--debug", action="store_true",
                                 help="show the traceback of an unexpected internal error")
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
        """Add the parser of a top-level command; ``func(args)`` runs it."""
        if name in _GROUPS:
            raise ValueError(f"{name} is a group; use CLI.subcommand")
        p = self._top_parser(name)
        p.set_defaults(func=func)
        return p

    def subcommand(self, group: str, name: str, help: str,
                   func: Callable[[argparse.Namespace], int | None]) -> argparse.ArgumentParser:
        """Add the parser of ``group name`` (e.g. ``train tokenizer``); ``func(args)`` runs it."""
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


def _one_line(text: str) -> str:
    """Put a message on one line (multi-line messages are joined with '; ')."""
    parts = [re.sub(r"^-\s+", "", p.strip()) for p in str(text).splitlines()]  # "  - item" bullets
    return "; ".join(p for p in parts if p) or "(no message)"


def _os_error(exc: OSError) -> str:
    """Describe an OSError in one user-facing line: the path, what happened, what was expected."""
    name = exc.filename if exc.filename is not None else ""
    what = {
        errno.ENOENT: "no such file or folder",
        errno.EISDIR: "is a folder; expected a file",
        errno.ENOTDIR: "a part of this path is a file; expected a folder",
        errno.EACCES: "permission denied; expected a readable/writable path",
        errno.EPERM: "operation not permitted; expected a readable/writable path",
        errno.ENOSPC: "no space left on the device",
        errno.EROFS: "read-only file system; expected a writable path",
        errno.EEXIST: "already exists",
        errno.ENAMETOOLONG: "file name too long",
    }.get(exc.errno or -1, exc.strerror or type(exc).__name__)
    return f"{name}: {what}" if name else what


def _report(exc: BaseException, debug: bool) -> int:
    """Print one line for an exception that ended a command; the exit status."""
    if isinstance(exc, PGR2MError):
        print(f"pgr2m: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    if isinstance(exc, OSError) and exc.errno is not None and not isinstance(exc, BrokenPipeError):
        print(f"pgr2m: error: {_one_line(_os_error(exc))}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return 2
    if isinstance(exc, UnicodeDecodeError):
        print(f"pgr2m: error: an input is not UTF-8 text ({_one_line(exc)}); expected UTF-8", file=sys.stderr)
        return 2
    if isinstance(exc, MemoryError):
        print("pgr2m: error: out of memory; expected inputs small enough for this machine", file=sys.stderr)
        return 2
    if debug:
        traceback.print_exc()
    else:
        print(f"pgr2m: internal error: {type(exc).__name__}: {_one_line(exc)[:300]} "
              "(a bug; rerun with --debug for the traceback)", file=sys.stderr)
    return 1


def _broken_pipe() -> int:
    """stdout's reader went away (``| head``): silence the final flush and end like a SIGPIPE'd tool."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default: ``sys.argv[1:]``) and return the exit status.

    A pgr2m error is one line on stderr and exit status 2; anything else is a bug: one line and status 1 (the
    traceback with ``--debug``).
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        return _broken_pipe()
    except Terminated:
        print("pgr2m: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("pgr2m: interrupted", file=sys.stderr)
        return 130


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is (:func:`entry`), so that what it was writing is removed as on Ctrl-C.

    Killed outright, a recipe left its staging folder and a write its temporary file beside the output (removed by
    the next run only)."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


_EXIT_STATUS: list[int] = []     # set by entry() once main has returned: the status _end_now exits with


def entry() -> int:
    """Run the ``pgr2m`` console script (and ``python -m pgr2m``): :func:`main`, then a quicker end of the process.

    Once ``main`` has returned, the process ends without tearing down the modules it imported: Python's
    shutdown walked torch's objects and unloaded its modules for 0.32 s of every command that imported torch
    (``python -c "import torch"``: 1.53 s, 1.21 s ending with ``os._exit``). :func:`_end_now` is registered
    before anything heavy is imported, so it runs last among the atexit handlers (they run in reverse order):
    non-daemon threads have been joined and every later handler (torch's, multiprocessing's, tempfile's) has run;
    it then shuts logging down (its handler came first), flushes stdout and stderr and exits with main's status.
    An exception that escapes ``main`` ends the process the usual way. Library callers of :func:`main` are
    unaffected."""
    import atexit

    atexit.register(_end_now)
    import signal

    signal.signal(signal.SIGTERM, _on_sigterm)
    rc = main()
    _EXIT_STATUS.append(int(rc))
    return rc


def _end_now() -> None:
    """End a finished command as the last atexit handler: shut logging down, flush, exit with main's status."""
    if not _EXIT_STATUS:
        return
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):       # a closed pipe or stream: nothing more can be said on it
            pass
    os._exit(_EXIT_STATUS[0])


def _joined_spans(argv: list[str]) -> list[str]:
    """Return ``argv`` with ``--frames -5:10`` joined as ``--frames=-5:10``.

    argparse takes a value starting with "-" for an option and says only "expected one argument"; joined, the
    span's own check names what is wrong with it."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] == "--frames" and a.startswith("-") and ":" in a:
            out[-1] = f"--frames={a}"
        else:
            out.append(a)
    return out


def _main(argv: Sequence[str] | None) -> int:
    from pgr2m.cli.values import check_values

    cli = _build()
    args = cli.parser.parse_args(_joined_spans(sys.argv[1:] if argv is None else list(argv)))
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        cli.parser.print_help(sys.stderr)
        return 2
    try:
        check_values(args)
        rc = func(args)
        sys.stdout.flush()
    except (KeyboardInterrupt, BrokenPipeError):
        raise
    except RecursionError as exc:  # before Exception: a too-deep input, not a bug of ours
        print(f"pgr2m: error: an input is nested too deeply ({_one_line(exc)}); expected a shallower structure",
              file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the one place every error becomes one line
        return _report(exc, args.debug or bool(os.environ.get("PGR2M_DEBUG")))
    return int(rc or 0)
