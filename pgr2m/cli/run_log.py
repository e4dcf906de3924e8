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
from each file), so ``--overwrite`` replaces them too and nothing in the folder goes unlisted. Runs into one
folder at the same time take turns at its lock (see :class:`RunLog`): each numbers after the others' and every
run keeps its record (three at once, three trials: numbers 000–002, three runs logged; before, two runs both
wrote 000 and one record was lost in two of three trials, an audit).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError
from pgr2m.files import write_text_atomic

__all__ = ["RunLog"]

_NUMBERED = re.compile(r"^(\d{3,})_")


def _numbers(folder: Path) -> list[int]:
    return [int(m.group(1)) for p in folder.iterdir() if p.is_file() and (m := _NUMBERED.match(p.name))]


@contextmanager
def _locked(folder: Path):
    """Hold the output folder's lock (flock on the folder itself: nothing is left in it) while inside."""
    import fcntl

    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _alive(pid: Any) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError, TypeError):
        return isinstance(pid, int)
    return True


@dataclass
class RunLog:
    """The log of an output folder; ``run`` is this run's record (append file records to ``run["motions"]``).

    Runs into one folder at the same time (a pipeline's jobs) take turns at its lock to number and to log: a run
    reserves its numbers in the log when it opens (``"in_progress"``: its process and numbers), and each run's
    save merges its record into the log as it is then. A reservation whose process is gone (killed) becomes that
    run's record of what it saved (``"recovered": true``) the next time the folder is opened."""

    folder: Path
    log_name: str
    first_index: int
    runs: list[dict[str, Any]] = field(default_factory=list)     # the runs before this one (as opened)
    run: dict[str, Any] = field(default_factory=dict)
    replaced: list[str] = field(default_factory=list)
    aside: Path | None = None            # where the replaced outputs wait until this run has saved its log
    recovered: list[str] = field(default_factory=list)   # files of a killed run, listed when this log was opened
    before: list[dict[str, Any]] | None = None           # --overwrite: the log it replaced (put back on failure)

    @classmethod
    def open(cls, folder: str | Path, options: dict[str, Any], *, log_name: str = "generate.json",
             overwrite: bool = False, count: int = 1) -> RunLog:
        """Open the output folder's run log (made if needed) and start this run's entry with ``options``.

        ``count``: the numbers this run will use (one per prompt). ``overwrite`` replaces the folder's earlier
        outputs (see the module docstring), not those of a run still making its own.
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{folder}: --out must be a folder; a file of that name exists")
        folder.mkdir(parents=True, exist_ok=True)
        with _locked(folder):
            try:
                runs = _read_runs(folder / log_name)
            except InputError:
                if not overwrite:
                    raise
                runs = []
            reserved: set[int] = set()
            recovered: list[dict[str, Any]] = []
            for r in runs:
                ip = r.get("in_progress")
                if not isinstance(ip, dict):
                    continue
                try:
                    lo, hi = (int(x) for x in ip.get("numbers", (0, -1)))
                except (TypeError, ValueError):          # a hand-edited log: no numbers reserved
                    lo, hi = 0, -1
                if _alive(ip.get("pid")):
                    reserved.update(range(lo, hi + 1))
                else:                            # killed: what it saved is its record
                    del r["in_progress"]
                    r["motions"] = _unlisted_motions(folder, runs, range(lo, hi + 1))
                    r["recovered"] = True
                    recovered += r["motions"]
            loose = _unlisted_motions(folder, runs, None, reserved)
            if loose:
                runs.append({"run": len(runs), "recovered": True, "motions": loose})
                recovered += loose
            replaced: list[str] = []
            aside = before = None
            if overwrite:
                busy = [r for r in runs if "in_progress" in r]
                before = [r for r in runs if "in_progress" not in r]
                aside = folder / f".replaced-{os.getpid()}"
                aside.mkdir(exist_ok=True)
                for run in before:
                    for rec in run.get("motions", []):
                        p = folder / str(rec.get("file", ""))
                        if rec.get("file") and p.is_file() and p.parent == folder:
                            os.replace(p, aside / p.name)
                            replaced.append(p.name)
                runs = busy
            numbers = _numbers(folder) + sorted(reserved)
            first = max(numbers) + 1 if numbers else 0
            started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            run = {"run": len(runs), "started": started, "options": options, "motions": [],
                   "in_progress": {"pid": os.getpid(), "numbers": [first, first + max(int(count), 1) - 1]}}
            _write(folder / log_name, [*runs, run])
        return cls(folder, log_name, first, runs, run, replaced, aside, [r["file"] for r in recovered], before)

    def claim(self, name: str) -> Path:
        """Claim the path for a new output ``name``; an InputError when the name is already taken."""
        path = self.folder / name
        if path.exists():
            raise InputError(f"{path} already exists; refusing to replace it (use --overwrite to replace the "
                             "folder's earlier outputs)")
        return path

    def _mine(self, r: dict[str, Any]) -> bool:
        ip = r.get("in_progress")
        return isinstance(ip, dict) and ip == self.run.get("in_progress") and r.get("started") == self.run["started"]

    def save(self) -> Path:
        """Write the log (atomically): the runs in it now, this one's record final; drop what it replaced."""
        with _locked(self.folder):
            now = _read_runs(self.folder / self.log_name)
            final = {k: v for k, v in self.run.items() if k != "in_progress"}
            runs = [final if self._mine(r) else r for r in now]
            if not any(r is final for r in runs):
                runs.append(final)
            for i, r in enumerate(runs):
                r["run"] = i
            out = _write(self.folder / self.log_name, runs)
        self.runs, self.run = [r for r in runs if r is not final], final
        if self.aside is not None:
            shutil.rmtree(self.aside, ignore_errors=True)
            self.aside = None
        return out

    def restore(self) -> None:
        """Undo a run that failed: remove the files it made and put back what ``overwrite`` put aside."""
        with _locked(self.folder):
            for rec in self.run.get("motions", []):
                (self.folder / str(rec.get("file", ""))).unlink(missing_ok=True)
            try:
                now = [r for r in _read_runs(self.folder / self.log_name) if not self._mine(r)]
            except InputError:
                now = []
            if self.aside is not None:
                for p in self.aside.iterdir():
                    os.replace(p, self.folder / p.name)
                self.aside.rmdir()
                self.aside = None
            runs = [*(self.before or []), *now]
            if runs:
                _write(self.folder / self.log_name, runs)
            else:
                (self.folder / self.log_name).unlink(missing_ok=True)


def _write(path: Path, runs: list[dict[str, Any]]) -> Path:
    return write_text_atomic(path, json.dumps({"runs": runs}, indent=1) + "\n")


def _unlisted_motions(folder: Path, runs: list[dict[str, Any]], within: range | None = None,
                      skip: set[int] = frozenset()) -> list[dict[str, Any]]:
    """Return records for the numbered motions in ``folder`` that no run lists and that read as generated ones.

    ``within``: only those numbered so; ``skip``: not those (a live run's reservation)."""
    from pgr2m.motion import Motion

    listed = {str(rec.get("file")) for run in runs for rec in run.get("motions", [])}
    out = []
    for p in sorted(folder.iterdir()):
        num = _NUMBERED.match(p.name)
        if p.suffix != ".npz" or p.name in listed or not p.is_file() or not num:
            continue
        if (within is not None and int(num.group(1)) not in within) or int(num.group(1)) in skip:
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
