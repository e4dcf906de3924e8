"""How many CPU threads each generation stage runs on, and the BLAS pool kept out of torch's way.

Stages (:data:`STAGES`): ``text_encoder`` (text → condition prefix), ``base`` (pose codes), ``refine``
(residual codes), ``decode`` (tokenizer decoder), ``joints`` (features → joints + rigid bones) and
``cleanup`` (motion clean-up, when a pipeline has one).

Two causes of "2 threads slower than 1" on a small CPU, both found on the 2-core development machine while it
was shared with other jobs (py-spy on the sampling loop; ``bench/bench_paper_config.py``):

* **two pools on the same cores.** A batch-1 cached step sends its matrix–vector products through NumPy's
  OpenBLAS (:class:`pgr2m.model.blocks.StepLinear`) and everything else through torch's OpenMP pool. With both
  at 2 threads the main thread spent 43 % of the paper-size base sampler waiting in OpenBLAS's ``exec_blas``
  for its worker against 7 % in the ``sgemv`` kernel itself; with OpenBLAS held to one thread the wait is gone
  and the kernel is the largest item (40 %). So the two pools never both hold more than one thread
  (:func:`stage_threads`): NumPy's BLAS runs on one thread while torch's pool decides, and a stage whose
  products go through NumPy (``numpy_rows``) runs torch on one thread and may give NumPy's BLAS the idle
  cores instead (:data:`MIN_STEP_WIDTH`).
* **a gang of threads on a busy machine.** An OpenMP parallel region ends at a barrier that waits for its
  slowest thread; when another process holds one of the cores, every op of a 2-thread stage waits for a
  scheduler time slice. Stages made of many small ops pay that per op: decoding one paper-size motion (26M
  tokenizer, 196 frames) took 0.27–0.37 s on 1 thread and 1.3–1.8 s on 2. So a stage gets more than one thread
  only when its :data:`MIN_WORK` entry allows it (enough rows × width per op for a second thread to have work;
  none for joint recovery, whose ops are too small for torch to split at all) *and* that many cores are idle
  right now (:func:`idle_cores`: runnable tasks system-wide from ``/proc/loadavg``, not counting this
  process's own threads).

Thread counts do not change results here: torch's CPU kernels split work across threads by output rows, and
generation with 1 and 2 threads gives bit-identical motions (``tests/pipeline/test_threads.py``). The one
exception found, the decoder's convolutions over motions longer than ~10 s, always runs on one thread
(:data:`SINGLE_THREAD`).

``ThreadPlan(threads=N)`` (``--threads N``, the recipe key ``threads``, ``generate(..., threads=N)``) runs every
stage but the decoder (:data:`SINGLE_THREAD`) on exactly N threads, capped at the cores this process may use;
``ThreadPlan()`` is the default above.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Iterator, MutableMapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import torch

from pgr2m.errors import InputError

log = logging.getLogger(__name__)

__all__ = ["STAGES", "MIN_WORK", "SINGLE_THREAD", "MIN_STEP_WIDTH", "ThreadPlan", "usable_cores", "idle_cores",
           "stage_threads", "as_plan"]

STAGES = ("text_encoder", "base", "refine", "decode", "joints", "cleanup")

# Per stage: the smallest rows × width per op (rows: the batch of a cached step, or tokens × batch of a full
# pass; width: the model's) given a second torch thread; None = never (ops too small for torch to split, so
# extra threads only spin). A batch-1 step keeps torch on one thread: its products are matrix–vector ones (through
# NumPy in float32, see MIN_STEP_WIDTH), and on the shared machine a second torch thread made it slower (paper
# base sampler, 49 tokens: 7.7–19 s on 1 thread, 25–51 s on 2 with OpenBLAS held to 1, 72–142 s with both pools
# on 2).
MIN_WORK: dict[str, int | None] = {
    "text_encoder": 32 * 384,
    "base": 32 * 256,
    "refine": 32 * 256,
    "decode": 196 * 512,
    "joints": None,
    "cleanup": None,
}
# Stages that always run on one thread, whatever the plan: the tokenizer decoder's convolutions over a motion
# longer than ~10 s split their sums differently on 2 threads (features up to 3e-7 apart, joints 7.6e-6 m on a
# 30 s shot, an audit), and decoding a 60 s shot takes 0.022 s on 1 thread against 0.018 on 2.
SINGLE_THREAD = ("decode",)

# The smallest model width whose batch-1 cached step gives NumPy's BLAS the idle cores (torch then on one
# thread). Such a step is a matrix–vector product per Linear, bound by reading the weights from memory; one
# step over every Linear of a model (qkv, proj, fc, out per layer; best of 30 on the quiet 2-core machine,
# OpenBLAS on 1 → 2 threads): width 256 ×1.03, 384 ×1.20, 512 ×1.40, 768 ×1.85, 1024 (the paper's, 18 layers)
# ×1.46. OpenBLAS splits a matrix–vector product by output rows, so the numbers do not change (test).
MIN_STEP_WIDTH = 512


def usable_cores() -> int:
    """Count the CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):   # not Linux
        return max(1, os.cpu_count() or 1)


def _own_running() -> int:
    """Count this process's threads that are running or runnable now (they count in /proc/loadavg too)."""
    n = 0
    try:
        for task in Path("/proc/self/task").iterdir():
            stat = (task / "stat").read_text()
            n += stat[stat.rindex(")") + 2] == "R"
    except OSError:
        return 1
    return max(1, n)


def idle_cores() -> int:
    """Usable cores not taken by other processes right now, at least 1 (all of them where /proc is absent)."""
    cores = usable_cores()
    try:
        running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return cores
    return max(1, min(cores, cores - (running - _own_running())))


def _check_stage(stage: str) -> None:
    if stage not in STAGES:
        raise InputError(f"unknown stage {stage!r}; expected one of {list(STAGES)}")


_SAID_CAPPED: set[tuple[int, int]] = set()


@dataclass(frozen=True)
class ThreadPlan:
    """Thread counts per stage.

    ``threads`` None: :data:`MIN_WORK` and the idle cores decide; N ≥ 1: every stage runs on N threads
    (capped at :func:`usable_cores`, so torch never oversubscribes the CPU)."""

    threads: int | None = None

    def __post_init__(self) -> None:
        if self.threads is not None and (not isinstance(self.threads, int) or self.threads < 1):
            raise InputError(f"threads must be a whole number ≥ 1 (or unset for automatic); got {self.threads!r}")
        cores = usable_cores() if self.threads is not None else 0
        if self.threads is not None and self.threads > cores and (self.threads, cores) not in _SAID_CAPPED:
            _SAID_CAPPED.add((self.threads, cores))    # once: a plan is made per call (--threads 99 was silent)
            log.warning("threads %d: this process may use %d core(s); each stage runs on at most %d",
                        self.threads, cores, cores)

    def count(self, stage: str, rows: int = 1, width: int = 1) -> int:
        """Threads for ``stage`` doing ops of ``rows`` rows × ``width`` columns."""
        _check_stage(stage)
        if stage in SINGLE_THREAD:
            return 1
        if self.threads is not None:
            return min(self.threads, usable_cores())
        need = MIN_WORK[stage]
        if need is None or rows * width < need:
            return 1
        return min(usable_cores(), idle_cores())

    def blas_count(self, stage: str, width: int = 1) -> int:
        """Threads for NumPy's BLAS in ``stage`` when its products go through NumPy one row at a time.

        N when the plan fixes N (capped at :func:`usable_cores`); otherwise the idle cores for a model of
        ``width`` ≥ :data:`MIN_STEP_WIDTH`, else one."""
        _check_stage(stage)
        if self.threads is not None:
            return min(self.threads, usable_cores())
        return min(usable_cores(), idle_cores()) if width >= MIN_STEP_WIDTH else 1


def as_plan(threads: int | ThreadPlan | None) -> ThreadPlan:
    """``threads`` as a plan: a plan as given, a count (every stage), or None (automatic)."""
    return threads if isinstance(threads, ThreadPlan) else ThreadPlan(threads)


_BLAS: tuple[int, object] | None = None     # (len(sys.modules) when scanned, threadpoolctl's controller)


def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries.

    Scanning them costs about a millisecond, so the view is kept, and made again once modules were imported
    since: a BLAS comes with an extension module (SciPy's, loaded by the renderer after the first stage), and
    a kept view would leave it out of every later stage's limit."""
    global _BLAS
    if _BLAS is None or _BLAS[0] != len(sys.modules):
        from threadpoolctl import ThreadpoolController

        controller = ThreadpoolController()
        _BLAS = (len(sys.modules), controller)
    return _BLAS[1]


@contextmanager
def stage_threads(plan: ThreadPlan, stage: str, rows: int = 1, width: int = 1,
                  timings: MutableMapping[str, float] | None = None, numpy_rows: bool = False) -> Iterator[int]:
    """Run a block as ``stage``: torch on :meth:`ThreadPlan.count` threads and NumPy's BLAS on one.

    ``numpy_rows``: the block's products go through NumPy one row at a time (a float32 batch-1 cached step,
    :class:`pgr2m.model.blocks.StepLinear`); then NumPy's BLAS gets :meth:`ThreadPlan.blas_count` threads and
    torch one, so the two pools never both run more than one. Both are put back afterwards; yields torch's
    thread count. ``timings`` (stage → seconds) accumulates the block's wall time."""
    blas = plan.blas_count(stage, width) if numpy_rows else 1
    n = 1 if blas > 1 else plan.count(stage, rows, width)
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    t0 = time.perf_counter()
    try:
        with _blas_controller().limit(limits=blas, user_api="blas"):
            yield n
    finally:
        if timings is not None:
            timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - t0
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
