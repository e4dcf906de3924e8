"""Pose-parser throughput on the CPU: frames parsed per second (target: >= 100,000 frames/s, issue 3).

Run: ``.venv/bin/python bench/bench_posecodes.py [--frames N] [--batch B] [--threads K] [--repeats R]``.
Input: the procedural walk tiled to N frames (float32), parsed in chunks of B frames, deterministic (no jitter)
and with jitter; prints the best of R runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pgr2m.data.procedural import walk
from pgr2m.posecodes import parse


def _time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--batch", type=int, default=50_000, help="frames per parse() call")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    clip = walk(seconds=10.0).positions  # (200, 22, 3)
    joints = torch.from_numpy(np.resize(clip, (args.frames, 22, 3)).copy())
    chunks = joints.split(args.batch)

    def run(generator=None, convention="body"):
        for c in chunks:
            parse(c, convention=convention, generator=generator)

    run()  # warm-up
    print(f"pose parser, {args.frames} frames in chunks of {args.batch}, {args.threads} thread(s), "
          f"torch {torch.__version__}")
    for label, fn in (
        ("body, deterministic", lambda: run()),
        ("official, deterministic", lambda: run(convention="official")),
        ("body, jitter", lambda: run(torch.Generator().manual_seed(0))),
    ):
        s = _time(fn, args.repeats)
        print(f"  {label:<24} {args.frames / s:>12,.0f} frames/s  ({s * 1e3:.1f} ms)")
    one = torch.from_numpy(clip[:196])
    s = _time(lambda: [parse(one) for _ in range(20)], args.repeats) / 20
    print(f"  one 196-frame clip       {196 / s:>12,.0f} frames/s  ({s * 1e3:.2f} ms per call)")


if __name__ == "__main__":
    main()
