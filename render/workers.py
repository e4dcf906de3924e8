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

import numpy as np

from pgr2m.errors import PGR2MError

__all__ = ["render_in_workers"]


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
