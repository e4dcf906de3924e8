"""Worker processes for a recipe's jobs: spawned interpreters, and a second chance when one of them dies.

Jobs run in ``spawn``-started processes (nothing inherited through a fork: no OpenGL context, no thread pool).
A crash in native code (the rasteriser, a codec, the allocator reporting a corrupted heap) kills the whole worker
process, and :class:`concurrent.futures.ProcessPoolExecutor` then fails every job it had not finished with
``BrokenProcessPool``. Outputs are written atomically and a finished job's files are complete, so the jobs that had
not finished are run once more in a fresh pool (a warning names them); the finished ones are kept. A job that is
still unfinished when a second pool breaks fails the run with a :class:`~pgr2m.errors.PGR2MError` naming it —
what a crash that repeats needs is a person, and ``--workers 1`` runs the jobs in the caller's process, where the
crash shows its traceback. Each worker turns on :mod:`faulthandler`, so a crash prints the worker's Python stack to
its stderr.

Shapes: none (jobs are opaque, with a ``name``).
"""

from __future__ import annotations

import faulthandler
import logging
from collections.abc import Callable, Sequence
from typing import Any

from pgr2m.errors import PGR2MError

__all__ = ["run_in_workers", "WorkerCrash"]

log = logging.getLogger(__name__)


class WorkerCrash(PGR2MError):
    """Worker processes died twice while jobs were unfinished; ``jobs`` names them."""

    def __init__(self, jobs: Sequence[str]):
        self.jobs = list(jobs)
        super().__init__(
            f"a worker process died twice while running job(s) {', '.join(self.jobs)} (a crash in native code; "
            "its message, and with it the worker's Python stack, is on stderr above); the other jobs finished. "
            "Run again with --workers 1 to make these jobs in this process, where the crash keeps its traceback"
        )


def _start(initializer: Callable[..., None] | None, initargs: tuple) -> None:
    faulthandler.enable()                          # a fatal signal prints the worker's Python stack on stderr
    if initializer is not None:
        initializer(*initargs)


def run_in_workers(jobs: Sequence[Any], call: Callable[[Any], Any], workers: int,
                   initializer: Callable[..., None] | None = None, initargs: tuple = (),
                   on_result: Callable[[Any], None] | None = None, attempts: int = 2) -> dict[str, Any]:
    """Run ``call(job)`` for every job in ``workers`` spawned processes; return {job.name: result}.

    ``call``, ``initializer`` and the jobs must pickle (module-level functions, :func:`functools.partial` of
    them). ``on_result(result)`` runs in this process as each job finishes. Jobs a dead worker left unfinished
    are run again in a fresh pool, up to ``attempts`` pools in all; then :class:`WorkerCrash`. An exception a
    job raises (not a crash) is raised here as it is."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    done: dict[str, Any] = {}
    todo = list(jobs)
    for attempt in range(1, attempts + 1):
        broken = False
        with ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))), mp_context=mp.get_context("spawn"),
                                 initializer=_start, initargs=(initializer, initargs)) as pool:
            futures = {pool.submit(call, job): job.name for job in todo}
            for fut in as_completed(futures):
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                done[futures[fut]] = res
                if on_result:
                    on_result(res)
        todo = [job for job in todo if job.name not in done]
        if not broken or not todo:
            return done
        if attempt < attempts:
            log.warning("a worker process died (a crash in native code; its message is on stderr above) while "
                        "job(s) %s were unfinished; running them again in new worker processes",
                        ", ".join(job.name for job in todo))
    raise WorkerCrash([job.name for job in todo])
