"""Run corpus cases through ``pgr2m.cli.main`` in forked children and judge each outcome.

Each command runs in its own forked process (the parent imports pgr2m once, so a case costs its own work only),
in the case's folder, with stdout and stderr captured to files, an address-space limit, and a wall-clock limit
after which it is killed and counted as a hang. :func:`judge` says whether the outcome is one of the two allowed
ones (a correct result, or exit 2 with exactly one line naming the input) and that no temporary file was left.
"""

from __future__ import annotations

import os
import resource
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from corpus import Case  # noqa: F401 - re-exported for callers

__all__ = ["Outcome", "run_case", "judge", "preload", "KINDS"]

# outcome kinds, in the table's column order
KINDS = ("exit 0", "partial", "clean exit 2", "traceback", "internal error", "exit 2 several lines", "hang",
         "crash", "pipe ok")


@dataclass
class Outcome:
    kind: str
    rc: int | None
    stdout: str
    stderr: str
    seconds: float
    orphans: list[str]


def preload() -> None:
    """Import what the commands use before forking (children share it) and quiet the progress bars."""
    os.environ["TQDM_DISABLE"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import pgr2m.cli  # noqa: F401
    import pgr2m.data.importer  # noqa: F401
    import pgr2m.data.motion_io  # noqa: F401
    import pgr2m.exporters  # noqa: F401
    import pgr2m.posecodes.document  # noqa: F401
    import pgr2m.recipe  # noqa: F401


def _one_core() -> None:
    """Hold this forked child to one core, torch's pool to one thread.

    The child is forked from the test process, whose OpenMP pool has run (earlier tests, 2 threads), and
    libgomp is not fork-safe: the child's first parallel region waits for pool threads that were not forked,
    for ever ("generate --n 100 streams" hung past 120 s in a full slow run, where pgr2m's thread plan gave a
    stage 2 threads on idle cores). On one core every stage's plan is one thread (``--threads N`` is capped at
    the usable cores), and a one-thread torch op runs inline, outside any parallel region."""
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except (AttributeError, OSError):   # not Linux
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _child(argv: list[str], folder: Path, out_path: Path, err_path: Path, pipe_w: int | None) -> None:
    try:
        _one_core()
        os.chdir(folder)
        out_fd = pipe_w if pipe_w is not None else os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        err_fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(out_fd, 1)
        os.dup2(err_fd, 2)
        sys.stdout = os.fdopen(1, "w", buffering=1 if pipe_w is None else -1)
        sys.stderr = os.fdopen(2, "w", buffering=1)
        limit = 12 * 2**30
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from pgr2m.cli import main

        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code if isinstance(exc.code, int) else 2
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            rc = 141
        sys.stderr.flush()
        os._exit(int(rc or 0))
    except BaseException:  # noqa: BLE001 - anything that escapes main is what this corpus looks for
        try:
            traceback.print_exc()
            sys.stderr.flush()
        finally:
            os._exit(99)


def _run_one(argv: list[str], folder: Path, timeout: float, tag: str, pipe: bool) -> tuple[int | None, str, str,
                                                                                            bool]:
    out_path, err_path = folder.parent / f"{folder.name}.{tag}.out", folder.parent / f"{folder.name}.{tag}.err"
    r = w = None
    if pipe:
        r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        if r is not None:
            os.close(r)
        _child(argv, folder, out_path, err_path, w)
    if w is not None:
        os.close(w)
    if r is not None:  # a reader that takes one line and goes away, like `head -1`
        with os.fdopen(r, "rb") as f:
            f.readline()
    t0 = time.monotonic()
    status = None
    while time.monotonic() - t0 < timeout:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.02)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        status = None
    read = lambda p: p.read_text(errors="replace") if p.exists() else ""  # noqa: E731
    out, err = read(out_path), read(err_path)
    for p in (out_path, err_path):
        p.unlink(missing_ok=True)
    if status is None:
        return None, out, err, True
    rc = os.waitstatus_to_exitcode(status)
    return rc, out, err, False


def _orphans(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if ".pgr2m-" in p.name)


def run_case(case: Case, folder: Path, timeout: float = 60.0) -> Outcome:
    """Make the case's inputs in ``folder`` (created), run its command(s), classify the outcome."""
    folder.mkdir(parents=True, exist_ok=True)
    case.make(folder)
    args = case.args(folder)
    pipe = "|head" in args
    args = [a for a in args if a != "|head"]
    commands, cur = [], []
    for a in args:
        if a == "&&":
            commands.append(cur)
            cur = []
        else:
            cur.append(a)
    commands.append(cur)
    t0 = time.monotonic()
    out = err = ""
    rc: int | None = 0
    hang = False
    for k, argv in enumerate(commands):
        rc, o, e, hang = _run_one(argv, folder, timeout, str(k), pipe)
        out, err = out + o, err + e
        if hang or rc != 0:
            break
    seconds = time.monotonic() - t0
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("WARNING ")]
    if hang:
        kind = "hang"
    elif "Traceback (most recent call last)" in err:
        kind = "traceback"
    elif rc is not None and rc < 0:
        kind = "crash"
    elif rc == 1 and "internal error" in err:
        kind = "internal error"
    elif pipe and rc in (0, 141):
        kind = "pipe ok"
    elif rc == 2 and "files failed:" in out:            # an import that skipped the files it names
        kind = "partial"
    elif rc == 2:
        kind = "clean exit 2" if len(lines) == 1 else "exit 2 several lines"
    elif rc == 0:
        kind = "exit 0"
    elif rc == 1:
        kind = "partial"
    else:
        kind = "crash"
    return Outcome(kind, rc, out, err, seconds, _orphans(folder))


def judge(case: Case, res: Outcome, folder: Path) -> str | None:
    """None when the outcome is allowed for the case; else why not."""
    if res.orphans:
        return f"left temporary files {res.orphans}"
    err_line = next((ln for ln in res.stderr.splitlines() if "error" in ln), res.stderr.strip()[:300])

    def outputs_ok() -> str | None:
        missing = [o for o in case.outputs if not (folder / o).is_file() or (folder / o).stat().st_size == 0]
        if missing:
            return f"exit {res.rc} but missing outputs {missing}"
        if case.check is not None and not case.check(folder):
            return f"exit {res.rc} but the result is wrong (check failed)"
        return None

    def error_ok() -> str | None:
        if res.kind != "clean exit 2":
            return f"{res.kind} (rc {res.rc}): {res.stderr.strip()[-400:]}"
        if case.names and not any(n in err_line for n in case.names):
            return f"the error line names none of {list(case.names)}: {err_line}"
        if case.check is not None and not case.check(folder):
            return "exit 2 but the check failed"
        return None

    if case.expect == "pipe":
        return None if res.kind == "pipe ok" else f"{res.kind} (rc {res.rc}): {res.stderr.strip()[-300:]}"
    if case.expect == "partial":
        if res.kind != "partial":
            return f"{res.kind} (rc {res.rc}): expected a partial import naming the bad file; {err_line}"
        if case.names and not any(n in res.stdout for n in case.names):
            return f"the failure report names none of {list(case.names)}"
        return outputs_ok()
    if case.expect == "ok":
        if res.kind != "exit 0":
            return f"{res.kind} (rc {res.rc}), expected a result: {res.stderr.strip()[-400:]}"
        return outputs_ok()
    if case.expect == "error":
        if res.kind == "exit 0":
            return "exit 0, expected a clean refusal (a silently wrong result)"
        return error_ok()
    # either
    if res.kind == "exit 0":
        return outputs_ok()
    return error_ok()
