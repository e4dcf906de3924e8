"""An output folder that keeps every run: numbered files continue, and a JSON log lists each run.

``pgr2m generate`` (and any command that writes ``NNN_<name>.<ext>`` files into a folder a user may reuse) opens
its ``--out`` through :class:`RunLog`:

* a folder that already holds outputs is **appended to**: new files are numbered after the highest number
  present, and the log (``generate.json``) gains one run record ``{"started", "options", "motions": [...]}``
  while keeping every earlier one (a log in the old one-run form ``{"motions": [...]}`` becomes the first run);
* ``overwrite=True`` replaces the earlier outputs: the files the old log lists are put aside (a hidden folder in
  it) while the run makes its own, removed when it has saved its log (:meth:`RunLog.save`) and put back if it
  fails (:meth:`RunLog.restore`: a run that failed after ``--overwrite`` left nothing, an audit); numbering starts
  at 000 and the log holds this run only.

Nothing is replaced silently: a new file never takes the name of an existing one (:meth:`RunLog.claim` refuses).
A run killed outright (SIGKILL, a power cut) leaves motions it had saved but not logged: the next open lists
those that read as a generated motion as a run of their own (``"recovered": true``, their text, seed and length
from each file), so ``--overwrite`` replaces them too and nothing in the folder goes unlisted.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError
from pgr2m.files import write_text_atomic

__all__ = ["RunLog"]

_NUMBERED = re.compile(r"^(\d{3,})_")


def _numbers(folder: Path) -> list[int]:
    return [int(m.group(1)) for p in folder.iterdir() if p.is_file() and (m := _NUMBERED.match(p.name))]


@dataclass
class RunLog:
    """The log of an output folder; ``run`` is this run's record (append file records to ``run["motions"]``)."""

    folder: Path
    log_name: str
    first_index: int
    runs: list[dict[str, Any]] = field(default_factory=list)
    run: dict[str, Any] = field(default_factory=dict)
    replaced: list[str] = field(default_factory=list)
    aside: Path | None = None            # where the replaced outputs wait until this run has saved its log
    recovered: list[str] = field(default_factory=list)   # files of a killed run, listed when this log was opened

    @classmethod
    def open(cls, folder: str | Path, options: dict[str, Any], *, log_name: str = "generate.json",
             overwrite: bool = False) -> RunLog:
        """Open the output folder's run log (made if needed) and start this run's entry with ``options``.

        ``overwrite`` replaces the folder's earlier outputs (see the module docstring).
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{folder}: --out must be a folder; a file of that name exists")
        folder.mkdir(parents=True, exist_ok=True)
        try:
            runs = _read_runs(folder / log_name)
        except InputError:
            if not overwrite:
                raise
            runs = []
        recovered = _unlisted_motions(folder, runs)
        if recovered:
            runs.append({"run": len(runs), "recovered": True, "motions": recovered})
        replaced: list[str] = []
        aside = None
        if overwrite:
            aside = folder / f".replaced-{os.getpid()}"
            aside.mkdir(exist_ok=True)
            for run in runs:
                for rec in run.get("motions", []):
                    p = folder / str(rec.get("file", ""))
                    if rec.get("file") and p.is_file() and p.parent == folder:
                        os.replace(p, aside / p.name)
                        replaced.append(p.name)
            log_file = folder / log_name
            if log_file.is_file():
                os.replace(log_file, aside / log_name)
            runs = []
        numbers = _numbers(folder)
        first = max(numbers) + 1 if numbers else 0
        started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        run = {"run": len(runs), "started": started, "options": options, "motions": []}
        return cls(folder, log_name, first, runs, run, replaced, aside, [r["file"] for r in recovered])

    def claim(self, name: str) -> Path:
        """Claim the path for a new output ``name``; an InputError when the name is already taken."""
        path = self.folder / name
        if path.exists():
            raise InputError(f"{path} already exists; refusing to replace it (use --overwrite to replace the "
                             "folder's earlier outputs)")
        return path

    def save(self) -> Path:
        """Write the log (atomically): every earlier run plus this one as it stands; drop what it replaced."""
        out = write_text_atomic(self.folder / self.log_name,
                                json.dumps({"runs": [*self.runs, self.run]}, indent=1) + "\n")
        if self.aside is not None:
            shutil.rmtree(self.aside, ignore_errors=True)
            self.aside = None
        return out

    def restore(self) -> None:
        """Undo a run that failed: remove the files it made and put back what ``overwrite`` put aside."""
        for rec in self.run.get("motions", []):
            (self.folder / str(rec.get("file", ""))).unlink(missing_ok=True)
        if self.aside is not None:
            for p in self.aside.iterdir():
                os.replace(p, self.folder / p.name)
            self.aside.rmdir()
            self.aside = None


def _unlisted_motions(folder: Path, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Return records for the numbered motions in ``folder`` that no run lists and that read as generated ones."""
    from pgr2m.motion import Motion

    listed = {str(rec.get("file")) for run in runs for rec in run.get("motions", [])}
    out = []
    for p in sorted(folder.iterdir()):
        if p.suffix != ".npz" or p.name in listed or not p.is_file() or not _NUMBERED.match(p.name):
            continue
        try:
            m = Motion.load(p)
        except Exception:                    # not a motion (a user's own file): left alone, as before
            continue
        if "seed" not in m.metadata or "text" not in m.metadata:
            continue
        out.append({"file": p.name, "frames": int(m.positions.shape[0]), "fps": m.fps,
                    **{k: m.metadata[k] for k in ("text", "seed", "backend", "model_hash") if k in m.metadata}})
    return out


def _read_runs(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not a readable run log ({exc}); move it away or use --overwrite") from None
    if isinstance(data, dict) and isinstance(data.get("runs"), list):
        return list(data["runs"])
    if isinstance(data, dict) and isinstance(data.get("motions"), list):     # the old one-run form
        return [{"run": 0, "motions": data["motions"]}]
    raise InputError(f"{path}: expected {{\"runs\": [...]}}; move it away or use --overwrite")
