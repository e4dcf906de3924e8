"""Checks on the command line's values, run once after parsing and before any work.

argparse checks types; these check meaning: numbers finite and in range (``--temperature nan``, ``--seconds inf``,
``--segments 100000``), and output paths usable before a long render or import starts (an ``--out`` that names a
folder where a file is wanted, a file where a folder is wanted, or an unwritable place). Each failure is one
:class:`~pgr2m.errors.InputError` line naming the option, the value and what was expected.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import NamedTuple

from pgr2m.errors import InputError

__all__ = ["Range", "VALUE_RANGES", "COMMAND_RANGES", "check_values", "check_output_file", "check_output_folder",
           "replacing"]


class Range(NamedTuple):
    """Accepted values of a numeric option: ``lo`` ≤ v ≤ ``hi`` (``lo_open``: lo < v), always finite."""

    lo: float
    hi: float
    lo_open: bool = False

    def problem(self, value: float) -> str | None:
        """Say what is wrong with ``value`` (None: it is in range), naming the accepted range."""
        left = f"> {self.lo:g}" if self.lo_open else f">= {self.lo:g}"
        expected = f"expected a finite number {left} and <= {self.hi:g}"
        if isinstance(value, float) and not math.isfinite(value):
            return expected
        low_ok = value > self.lo if self.lo_open else value >= self.lo
        return None if low_ok and value <= self.hi else expected


# option dest → accepted range (an option a command does not have is skipped)
VALUE_RANGES: dict[str, Range] = {
    "temperature": Range(0.0, 100.0, lo_open=True),
    "guidance": Range(0.0, 100.0, lo_open=True),
    "seconds": Range(0.0, 3600.0, lo_open=True),
    "n": Range(1, 1_000_000),
    "segments": Range(3, 64),
    "fps": Range(0.0, 1000.0, lo_open=True),
    "workers": Range(1, 256),
    "poses": Range(1, 64),
    "frame": Range(0, 10_000_000),
    "examples": Range(0, 10_000),
    "repeats": Range(1, 10_000),
    "seed": Range(0, 2**63 - 1),
    "steps": Range(1, 100_000_000),
    "batch_size": Range(1, 1_000_000),
    "lr": Range(0.0, 10.0, lo_open=True),
    "eval_every": Range(1, 100_000_000),
    "max_batches": Range(1, 100_000_000),
    "max_clips": Range(1, 100_000_000),
}

# a command whose option has a narrower range than VALUE_RANGES gives: (command, dest) → its range
COMMAND_RANGES: dict[tuple[str, str], Range] = {
    ("render", "fps"): Range(0.0, 240.0, lo_open=True),      # the renderer's limit (render.compose.RenderConfig)
}

# (command, subcommand) → how its --out is used: "file", "files" (a list) or "folder"
_OUT_KINDS: dict[tuple[str, str | None], str] = {
    ("render", None): "file",
    ("posecodes", None): "file",
    ("export", None): "files",
    ("retarget", None): "files",
    ("cleanup", None): "file",
    ("generate", None): "folder",
    ("edit", None): "folder",
    ("demo", None): "folder",
    ("recipe", "run"): "folder",
    ("data", "import-bvh"): "folder",
    ("eval", "report"): "folder",
    ("eval", "generation"): "file",
}


def _opt(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_values(args: argparse.Namespace) -> None:
    """Raise :class:`InputError` for the first numeric option out of range or unusable output path."""
    command = getattr(args, "command", None)
    for dest, rng in VALUE_RANGES.items():
        rng = COMMAND_RANGES.get((command, dest), rng)
        value = getattr(args, dest, None)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        msg = rng.problem(value)
        if msg:
            raise InputError(f"{_opt(dest)} {value!r}: {msg}")
    kind = _OUT_KINDS.get((command, getattr(args, "subcommand", None)))
    if kind is None:
        return
    if kind == "files":
        for out in getattr(args, "out", None) or []:
            check_output_file(out, "output")
        return
    out = getattr(args, "out", None)
    if not isinstance(out, str | os.PathLike):
        return
    if kind == "file":
        check_output_file(out, "--out")
    else:
        check_output_folder(out, "--out")


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe(base: Path, what: str, p: Path) -> None:
    """Create and remove a file in ``base``: permissions alone do not say (root on /proc, a read-only mount)."""
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(prefix=".pgr2m-probe-", dir=base)
    except OSError as exc:
        raise InputError(f"{what} {p}: cannot write in {base} ({exc.strerror or exc}); expected a writable "
                         "folder") from None
    os.close(fd)
    os.unlink(tmp)


def check_output_file(path: str | os.PathLike, what: str = "output") -> None:
    """``path`` can be written as a file: not a folder, its folder creatable and writable."""
    _not_empty(path, what)
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} {p}: is a folder; expected a file name")
    if str(path).endswith(os.sep):
        raise InputError(f"{what} {p}: ends with '{os.sep}'; expected a file name")
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise InputError(f"{what} {p}: {base} is a file, not a folder; expected a writable folder for it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"{what} {p}: cannot write in {base} ({_why_not(base)}); expected a writable folder")
    if p.exists() and not os.access(p, os.W_OK) and not os.access(p.parent, os.W_OK):
        raise InputError(f"{what} {p}: exists and cannot be replaced ({_why_not(p)})")
    _probe(base, what, p)


def check_output_folder(path: str | os.PathLike, what: str = "output folder") -> None:
    """``path`` can be used as an output folder: not a file, creatable and writable."""
    _not_empty(path, what)
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {p}: is a file; expected a folder (it is created if missing)")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise InputError(f"{what} {p}: {base} is a file, not a folder; expected a folder path")
    if not os.access(base, os.W_OK | os.X_OK):
        raise InputError(f"{what} {p}: cannot write in {base} ({_why_not(base)}); expected a writable folder")
    _probe(base, what, p)


def _not_empty(path: str | os.PathLike, what: str) -> None:
    """Refuse an empty path: ``--out ""`` (an unset shell variable) wrote into the current folder."""
    if not str(path).strip():
        raise InputError(f"{what} is empty; expected a path (an unset shell variable?)")


def _why_not(path: Path) -> str:
    """Why ``path`` cannot be written: its file system mounted read-only, or its permissions."""
    try:
        if os.statvfs(path).f_flag & os.ST_RDONLY:
            return "a read-only file system"
    except OSError:
        pass
    return "permission denied"


def not_an_input(out: str | os.PathLike, inputs, flag: str = "--out") -> None:
    """Refuse an output that is one of the command's own input files: the result would replace its source.

    ``pgr2m cleanup take.bvh --out take.bvh`` wrote the cleaned take over the mocap it was read from, with only
    "(replaced the file that was there)" to say so (an audit)."""
    o = Path(out)
    if not o.exists():
        return
    for given in inputs:
        if given is None or str(given).startswith("procedural:"):
            continue
        try:
            same = Path(given).exists() and os.path.samefile(o, given)
        except OSError:
            continue
        if same:
            raise InputError(f"{flag} {out}: it is the input {given} itself, and writing it would replace the "
                             f"source with the result; expected another output path")


def replacing(path: str | os.PathLike) -> str:
    """Return what to add to a command's "wrote PATH" line when PATH is there already (asked before writing).

    A command that writes the file it is told to replaces one that is there (as ``cp`` does), and says so."""
    return "  (replaced the file that was there)" if Path(path).is_file() else ""
