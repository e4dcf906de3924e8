"""Worker processes that render the frames of one movie between them.

On Mesa's CPU rasteriser a frame is a few hundred milliseconds of work that a single process does not spread over
the cores well (the Python side — posing, the shadow mask, the overlay, reading back — runs on one thread while
llvmpipe's threads wait, and the other way round). ``N`` worker processes, each with its own stage and one
rasteriser thread, render frames t ≡ k (mod N); the parent reads them back in order. A frame depends on its index
alone (pose, camera, shadow), so the frames are byte for byte the ones one process renders.

A worker is ``python -m pgr2m.render.workers``: it reads its job (the tracks and settings, pickled by the parent
process that started it) on stdin and writes raw RGB frames on stdout. Separate interpreters rather than
``multiprocessing`` so that nothing depends on how the caller's main module is written, and no OpenGL state or
thread is inherited through a fork.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from pgr2m.errors import InputError, PGR2MError

if TYPE_CHECKING:
    from pgr2m.render.compose import RenderConfig

__all__ = ["render_in_workers", "movie_workers", "WORKERS_ENV", "MIN_FRAMES_PER_WORKER"]

WORKERS_ENV = "PGR2M_RENDER_WORKERS"
MIN_FRAMES_PER_WORKER = 40  # below this a worker's start-up (imports, OpenGL context, shaders: ≈ 1 s) is not won back


def movie_workers(config: RenderConfig, frames: int) -> int:
    """Count the processes that render a movie of ``frames`` frames.

    ``config.workers`` if set, else ``PGR2M_RENDER_WORKERS`` if set, else 2 when there are 2+ cores, a core is
    idle right now and each worker gets ``MIN_FRAMES_PER_WORKER`` frames; otherwise 1. On a busy machine two
    workers lost: the clip of the README's Speed section went from 2.73 to 2.13 and 2.07 to 1.76 frames/s
    (load 6–7), the frames handed through pipes and each worker's start-up costing more than the second
    process won.
    """
    if config.workers is not None:
        return max(1, min(config.workers, frames))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    asked = os.environ.get(WORKERS_ENV, "").strip()
    if asked:                                             # set by callers that run several renders at once
        if not asked.isdigit() or int(asked) < 1:
            raise InputError(f"{WORKERS_ENV}={asked!r}: expected a whole number of render processes ≥ 1")
        return max(1, min(int(asked), frames, 4 * cores))  # (100 000 started 60 renderers on 2 cores; an audit)
    if cores < 2 or frames < 2 * MIN_FRAMES_PER_WORKER or _idle_cores(cores) < 1:
        return 1
    return 2


def _idle_cores(cores: int) -> int:
    """Cores no runnable task holds right now (``/proc/loadavg``'s running count, this process excluded)."""
    try:
        with open("/proc/loadavg") as f:
            running = int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return 0
    return max(0, cores - max(running - 1, 0))


def render_in_workers(
    tracks, config, caption, span, workers: int, frames: int, shape: tuple[int, int]
) -> Iterator[np.ndarray]:
    """Frames 0 … frames−1, (H, W, 3) uint8 with (H, W) = ``shape``, from ``workers`` processes, in order."""
    env = dict(os.environ)
    env.setdefault("LP_NUM_THREADS", "1")  # one context per core: one llvmpipe thread each is enough
    env.setdefault("OMP_NUM_THREADS", "1")
    procs, logs = [], []
    try:
        for k in range(workers):
            logs.append(tempfile.TemporaryFile())  # not a pipe: a chatty worker must never block on it
            p = subprocess.Popen(
                [sys.executable, "-m", "pgr2m.render.workers"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=logs[-1],
                env=env,
            )
            procs.append(p)
            p.stdin.write(pickle.dumps((tuple(tracks), config, tuple(caption), span, k, workers)))
            p.stdin.close()
        h, w = shape
        size = h * w * 3
        for t in range(frames):
            p = procs[t % workers]
            buf = _read_exactly(p.stdout, size)
            if buf is None:
                p.wait()
                logs[t % workers].seek(0)
                err = logs[t % workers].read().decode(errors="replace").strip().splitlines()
                raise PGR2MError(f"render worker {t % workers} stopped at frame {t}: {(err or ['no message'])[-1]}")
            yield np.frombuffer(buf, np.uint8).reshape(h, w, 3)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
            p.stdout.close()
        for f in logs:
            f.close()


def _read_exactly(stream, size: int) -> bytes | None:
    out = bytearray()
    while len(out) < size:
        chunk = stream.read(size - len(out))
        if not chunk:
            return None
        out += chunk
    return bytes(out)


def _main() -> None:
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything a library prints goes to stderr, never into the frames
    tracks, config, caption, span, k, workers = pickle.loads(sys.stdin.buffer.read())
    from pgr2m.render.compose import _build, _frame

    sc = _build(tracks, config, caption)
    try:
        for t in range(k, sc.n, workers):
            out.write(np.ascontiguousarray(_frame(sc, tracks, config, t, caption, span), np.uint8).tobytes())
            out.flush()
    except BrokenPipeError:
        pass  # the parent stopped reading (an error, or the caller stopped early)
    finally:
        sc.stage.close()


if __name__ == "__main__":
    _main()
