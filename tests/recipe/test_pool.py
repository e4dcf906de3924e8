"""Recipe worker processes: a worker that dies has its unfinished jobs run again once, then the run fails."""

from __future__ import annotations

import logging
import os
from functools import partial
from pathlib import Path
from typing import NamedTuple

import pytest

from pgr2m.recipe.pool import WorkerCrash, run_in_workers


class _Job(NamedTuple):
    name: str


def _square(job: _Job, folder: str, crash: str, times: int) -> tuple[str, int]:
    """The job's result, unless it is the ``crash`` job and has crashed fewer than ``times`` times: then the
    worker process dies at once (as a native crash kills it), leaving a mark per death in ``folder``."""
    if job.name == crash:
        marks = sorted(Path(folder).glob(f"{crash}.*"))
        if len(marks) < times:
            (Path(folder) / f"{crash}.{len(marks)}").touch()
            os._exit(3)
    return job.name, int(job.name[1:]) ** 2


JOBS = [_Job(f"j{i}") for i in range(4)]


def test_all_jobs_run_in_workers_and_report_as_they_finish(tmp_path):
    seen = []
    out = run_in_workers(JOBS, partial(_square, folder=str(tmp_path), crash="", times=0), 2, on_result=seen.append)
    assert out == {f"j{i}": (f"j{i}", i * i) for i in range(4)}
    assert sorted(seen) == sorted(out.values())


def test_a_dead_worker_has_its_unfinished_jobs_run_again(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="pgr2m.recipe.pool"):
        out = run_in_workers(JOBS, partial(_square, folder=str(tmp_path), crash="j2", times=1), 2)
    assert out == {f"j{i}": (f"j{i}", i * i) for i in range(4)}
    assert len(list(tmp_path.glob("j2.*"))) == 1                    # it died once, then ran
    assert "j2" in caplog.text and "running them again" in caplog.text


def test_a_worker_that_dies_again_fails_the_run_naming_the_job(tmp_path):
    with pytest.raises(WorkerCrash, match=r"job\(s\) .*j2.*--workers 1") as info:
        run_in_workers(JOBS, partial(_square, folder=str(tmp_path), crash="j2", times=5), 2)
    assert "j2" in info.value.jobs
    assert len(list(tmp_path.glob("j2.*"))) == 2                    # one death per pool, two pools


def test_a_job_that_raises_is_not_retried(tmp_path):
    with pytest.raises(ZeroDivisionError):
        run_in_workers([_Job("j0")], partial(_raise, folder=str(tmp_path)), 2)
    assert len(list(tmp_path.glob("ran.*"))) == 1


def _raise(job: _Job, folder: str) -> None:
    (Path(folder) / f"ran.{os.getpid()}").touch()
    raise ZeroDivisionError(job.name)
