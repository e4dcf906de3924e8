"""The fuzz corpus (tests/cli/fuzz/corpus.py) through the command line: every malformed or edge-case input ends in a
correct result or exit 2 with exactly one line naming it; never a traceback, a hang, a silently wrong result or
an orphaned temporary file. A fixed sample runs by default; the whole corpus in the slow tier.
(``tests/cli/fuzz/measure.py`` prints the same outcomes as issue #19's table.)"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))

from corpus import cases, sample  # noqa: E402
from runner import judge, preload, run_case  # noqa: E402

_SAMPLE = sample(14)
_SAMPLE_NAMES = {(c.group, c.name) for c in _SAMPLE}


@pytest.fixture(scope="module", autouse=True)
def _preloaded():
    preload()


def _run(case, tmp_path):
    folder = tmp_path / "case"
    res = run_case(case, folder, timeout=120.0)
    why = judge(case, res, folder)
    assert why is None, f"{case.group} | {case.name}: {why}"


@pytest.mark.parametrize("case", _SAMPLE, ids=[f"{c.group.split()[0]}-{c.name}" for c in _SAMPLE])
def test_fuzz_sample(case, tmp_path):
    _run(case, tmp_path)


_REST = [c for c in cases() if (c.group, c.name) not in _SAMPLE_NAMES]


@pytest.mark.slow
@pytest.mark.parametrize("case", _REST, ids=[f"{c.group.split()[0]}-{c.name}" for c in _REST])
def test_fuzz_all(case, tmp_path):
    _run(case, tmp_path)


def test_sample_covers_every_group():
    from corpus import GROUPS

    groups = {c.group for c in _SAMPLE}
    assert groups >= set(GROUPS) - {"huge files", "checkpoints / pickles"}, groups
    assert len(cases()) > 400


def test_orphaned_temp_file_of_a_killed_writer_is_removed(tmp_path):
    """A kill -9 between mkstemp and rename leaves a pid-tagged temp file; the next write into the folder
    removes it (and leaves a live writer's alone)."""
    import os
    import subprocess
    import time

    from pgr2m import files

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    orphan = tmp_path / f".x.npz{files.TEMP_MARK}{files._HOST}-{dead.pid}-abc.npz"
    live = tmp_path / f".y.npz{files.TEMP_MARK}{files._HOST}-{os.getpid()}-abc.npz"
    for p in (orphan, live):
        p.write_bytes(b"partial")
        os.utime(p, (time.time() - 60, time.time() - 60))
    files._cleaned.discard(str(tmp_path.resolve()))
    files.write_text_atomic(tmp_path / "z.txt", "ok")
    assert not orphan.exists() and live.exists() and (tmp_path / "z.txt").read_text() == "ok"
