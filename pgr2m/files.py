"""Atomic output files: everything pgr2m writes appears whole or not at all.

Writers build the bytes (or write to a temporary sibling) and rename into place, so an interrupted run never
leaves a half-written file under the final name. Temporary siblings are named ``.<name>.pgr2m-<pid>-<random><suffix>``;
a process killed with ``kill -9`` cannot remove its own, so the next write into the same folder removes every
such file whose process is gone (:func:`remove_orphans`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError

__all__ = ["atomic_path", "write_bytes_atomic", "write_text_atomic", "sha256_file", "sha256_bytes",
           "remove_orphans", "staging_folder", "read_bytes", "read_text", "read_json", "not_utf8", "file_stem",
           "TEMP_MARK"]

TEMP_MARK = ".pgr2m-"  # in every temporary name: ".<name>.pgr2m-<host>-<pid>-<random><suffix>"
_HOST = re.sub(r"[^A-Za-z0-9]+", "", socket.gethostname())[:32] or "host"
_ORPHAN = re.compile(r"^\..*\.pgr2m-(?P<host>[A-Za-z0-9]*)-(?P<pid>\d+)-")
_ORPHAN_AGE_S = 5.0  # a dead writer's file, if older than this (another host's: an hour)
_cleaned: set[str] = set()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_orphans(folder: str | os.PathLike) -> list[Path]:
    """Remove pgr2m's temporary files and staging folders in ``folder`` whose process is gone; return them."""
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _ORPHAN.match(e.name)
        if m is None:
            continue
        try:
            age = now - e.stat(follow_symlinks=False).st_mtime
            same_host = m["host"] == _HOST
            if (same_host and age > _ORPHAN_AGE_S and not _alive(int(m["pid"]))) or (
                    not same_host and age > 3600.0):
                if e.is_dir(follow_symlinks=False):       # a staging_folder
                    shutil.rmtree(e.path)
                else:
                    os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            continue
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the same folder; on success it is renamed to ``path``, on error removed.

    ``suffix`` defaults to the final file's suffix, for libraries that choose a format by extension.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.parent.resolve())
    if key not in _cleaned:  # once per folder and process: earlier killed runs' leftovers
        _cleaned.add(key)
        remove_orphans(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:100]}{TEMP_MARK}{_HOST}-{os.getpid()}-",
                                   suffix=suffix if suffix is not None else path.suffix, dir=path.parent)
    except OSError as exc:             # the user's path, not the temporary sibling's
        raise InputError(f"{path}: cannot be written ({exc.strerror or exc}); expected a writable folder for "
                         "it") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600; give the final file the usual permissions (0666 minus the umask)
        if tmp_path.exists():
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) == str(tmp_path):
            exc.filename = str(path)   # the user's path in the message (a full disk named the hidden sibling)
        raise


@contextlib.contextmanager
def staging_folder(parent: str | os.PathLike, name: str) -> Iterator[Path]:
    """Yield a new hidden folder in ``parent`` to make several files in before they are moved into place.

    It is removed on leaving, with whatever is still in it (a failure leaves nothing); one left by a killed
    process is removed by the next :func:`remove_orphans` of ``parent``."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    remove_orphans(parent)
    stage = Path(tempfile.mkdtemp(prefix=f".{name[:100]}{TEMP_MARK}{_HOST}-{os.getpid()}-", dir=parent))
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: the whole file or, on any failure, the old one."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` as UTF-8, atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def sha256_bytes(data: bytes) -> str:
    """Return the SHA-256 of ``data`` as hex."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | os.PathLike) -> str:
    """Return the SHA-256 of the file at ``path`` as hex, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------- reading
def read_bytes(path: str | os.PathLike, what: str) -> bytes:
    """Read a file the user named; an InputError in one line when it cannot be.

    ``what`` says what the file should be (e.g. "a recipe .toml file"); the message names the path, the
    problem (no such file, a folder, permission denied) and ``what``.
    """
    path = Path(path)
    if path.exists() and not path.is_dir() and not path.is_file():   # a pipe hung, a device read without end
        raise InputError(f"{path}: not a regular file; expected {what}")
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file; expected {what}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder; expected {what}") from None
    except PermissionError:
        raise InputError(f"{path}: permission denied; expected a readable {what.removeprefix('a ')}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc}); expected {what}") from None


def not_utf8(text: str) -> bool:
    """Return whether ``text`` holds bytes that were not UTF-8.

    Python keeps such bytes of a command line's arguments and of file names as lone surrogates."""
    return any(0xD800 <= ord(c) <= 0xDFFF for c in text)


def file_stem(text: str, sep: str = "_", limit: int | None = 40) -> str:
    """Return a file name stem made of ``text``: ASCII letters and digits, lower case, each other run as ``sep``.

    "²" counts as "2" (PGR²M); cut to ``limit`` characters (None: whole); "motion" when nothing is left."""
    stem = re.sub(r"[^a-z0-9]+", sep, text.replace("²", "2").lower()).strip(sep)
    return (stem if limit is None else stem[:limit]) or "motion"


def read_text(path: str | os.PathLike, what: str) -> str:
    """Read a UTF-8 text file the user named; an InputError in one line as :func:`read_bytes`, or if not UTF-8."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text; expected {what}") from None


def read_json(path: str | os.PathLike, what: str) -> Any:
    """Read a JSON file the user named; an InputError in one line as :func:`read_text`, or for bad JSON."""
    import json

    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc}); expected {what}") from None
