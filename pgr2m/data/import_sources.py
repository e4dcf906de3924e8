"""Where an import's BVH files come from: files, folders searched recursively, tar archives — and their clip ids.

:func:`iter_sources` yields each BVH with the ``.json`` labels or ``.txt`` captions beside it (an archive is read
in one sequential pass); a file or archive that cannot be read is reported (:func:`error_line`) and skipped.
:func:`assign_ids` gives every file a unique, deterministic clip id.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import tarfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from pgr2m.data.bvh import LIMITS
from pgr2m.errors import InputError, PGR2MError

__all__ = ["SourceItem", "iter_sources", "assign_ids", "error_line"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SourceItem:
    """One BVH file to import: its stem, where it came from, its text and its sidecar labels."""

    name: str  # file stem (captions are made from it)
    source: str  # display path
    text: str  # BVH text
    sidecar: str | None  # .json labels or .txt captions, if found next to it
    parts: tuple[str, ...] = ()  # folders from the source root down to the file (ids of same-named files)
    clip_id: str = ""  # the unique id its files are written under (set by :func:`assign_ids`)


def error_line(source: str, exc: BaseException) -> str:
    """One line for a file that failed: PGR2MError messages already name the file (and line)."""
    msg = " ".join(str(exc).split())[:300]
    if isinstance(exc, PGR2MError):
        return msg if source in msg else f"{source}: {msg}"
    return f"{source}: cannot be imported ({type(exc).__name__}: {msg or 'no message'})"


def iter_sources(sources: Iterable[str | os.PathLike], failures: list[tuple[str, str]]) -> Iterator[SourceItem]:
    """Every BVH item of ``sources``; a file or archive that cannot be read is added to ``failures``."""
    for src in sources:
        p = Path(src)
        if not p.exists():
            raise InputError(f"{p}: no such file or folder (expected .bvh files, folders or .tar.* archives)")
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.suffix.lower() == ".bvh" and f.is_file():
                    item = _read_item(f, failures, f.relative_to(p).parent.parts)
                    if item is not None:
                        yield item
        elif p.suffix.lower() == ".bvh":
            item = _read_item(p, failures, ())
            if item is not None:
                yield item
        elif tarfile.is_tarfile(p):
            yield from _iter_tar(p, failures)
        else:
            raise InputError(f"{p}: not a .bvh file, a folder or a tar archive")


def _read_item(f: Path, failures: list[tuple[str, str]], parts: tuple[str, ...]) -> SourceItem | None:
    try:
        if f.stat().st_size > LIMITS.max_bytes:
            raise InputError(f"{f}: the file is {f.stat().st_size / 2**20:.0f} MB; expected a BVH of at most "
                             f"{LIMITS.max_bytes / 2**20:.0f} MB")
        side = None
        for ext in (".json", ".txt"):
            s = f.with_suffix(ext)
            if s.is_file():
                side = s.read_text(encoding="utf-8", errors="replace")
                break
        return SourceItem(f.stem, str(f), f.read_text(encoding="utf-8", errors="replace"), side, parts)
    except Exception as exc:  # noqa: BLE001 - one unreadable file is reported and skipped
        failures.append((str(f), error_line(str(f), exc)))
        log.warning("skipped %s", failures[-1][1])
        return None


def _iter_tar(path: Path, failures: list[tuple[str, str]]) -> Iterator[SourceItem]:
    """Read an archive's BVH members in one sequential pass (compressed archives cannot seek cheaply).

    Items come in name order. A truncated or corrupt archive is reported; the members read whole before the
    damage are kept.
    """
    bvh: dict[str, tuple[str, str]] = {}
    side: dict[str, str] = {}
    try:
        with tarfile.open(path, mode="r:*") as tar:
            for m in tar:
                if not m.isfile():
                    continue
                stem, ext = os.path.splitext(m.name)
                ext = ext.lower()
                if ext not in (".bvh", ".json", ".txt"):
                    continue
                if m.size > LIMITS.max_bytes:
                    failures.append((f"{path}:{m.name}", f"{path}:{m.name}: {m.size / 2**20:.0f} MB; expected a "
                                     f"BVH of at most {LIMITS.max_bytes / 2**20:.0f} MB"))
                    continue
                text = tar.extractfile(m).read().decode("utf-8", errors="replace")
                if ext == ".bvh":
                    bvh[stem] = (m.name, text)
                else:
                    side.setdefault(stem, text)
    except Exception as exc:  # noqa: BLE001 - EOFError, tarfile.ReadError, lzma/zlib errors: a damaged archive
        failures.append((str(path), f"{path}: damaged archive after {len(bvh)} BVH files "
                         f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); the rest of it is skipped"))
        log.warning("skipped %s", failures[-1][1])
    for stem in sorted(bvh):
        name, text = bvh[stem]
        yield SourceItem(os.path.basename(stem), f"{path}:{name}", text, side.get(stem),
                    tuple(Path(stem).parent.parts))


_ID_CHARS = re.compile(r"[^A-Za-z0-9._-]+")


def assign_ids(items: list[SourceItem], mirror: bool) -> list[SourceItem]:
    """Give every file a unique, deterministic clip id.

    The id is the stem; stems shared by several files take folder prefixes until they differ (then a number);
    with ``mirror``, a real id equal to ``"M" + another id`` gets a ``_bvh`` suffix.
    """
    seen_sources: set[str] = set()
    unique = []
    for it in items:  # the same file named twice is imported once
        if it.source not in seen_sources:
            seen_sources.add(it.source)
            unique.append(it)
    ids = [_ID_CHARS.sub("_", it.name) or "clip" for it in unique]
    depth = [0] * len(unique)
    while True:
        groups: dict[str, list[int]] = {}
        for i, cid in enumerate(ids):
            groups.setdefault(cid, []).append(i)
        clashes = [g for g in groups.values() if len(g) > 1]
        if not clashes:
            break
        grew = False
        for g in clashes:
            for i in g:
                parts = unique[i].parts
                if depth[i] < len(parts):
                    depth[i] += 1
                    prefix = "_".join(_ID_CHARS.sub("_", p) for p in parts[len(parts) - depth[i]:])
                    ids[i] = f"{prefix}_{_ID_CHARS.sub('_', unique[i].name)}"
                    grew = True
        if not grew:  # same relative path in two sources: number them in source order
            for g in clashes:
                for n, i in enumerate(g[1:], start=2):
                    ids[i] = f"{ids[i]}_{n}"
    if mirror:
        taken = set(ids)
        changed = True
        while changed:
            changed = False
            for i, cid in enumerate(ids):
                if cid.startswith("M") and cid[1:] in taken:
                    new = f"{cid}_bvh"
                    while new in taken or new[1:] in taken:
                        new += "_bvh"
                    taken.discard(cid)
                    taken.add(new)
                    ids[i] = new
                    changed = True
    return [dataclasses.replace(it, clip_id=cid) for it, cid in zip(unique, ids, strict=True)]
