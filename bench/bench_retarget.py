"""Retargeting time for a 10 s clip onto the project's procedural characters. Target: under 1 s (issue 17).

    .venv/bin/python bench/bench_retarget.py [--seconds 10] [--repeats 5] [--threads 1]

Per character (Mixamo-named GLB with fingers; Unreal-named GLB, A-pose, twist and finger bones; Blender-named BVH
without a spine): the best and median wall time of ``retarget`` (joint map given) and of reading the character +
mapping + retargeting + writing a GLB/BVH (``retarget_to_file``), after one warm-up run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

from pgr2m.character import map_joints, read_character, retarget, retarget_to_file
from pgr2m.character.procedural import make_character, write_character
from pgr2m.data.procedural import walk

TARGET_S = 1.0
CHARACTERS = (
    ("mixamo", dict(style="mixamo"), ".glb"),
    ("unreal-apose", dict(style="unreal", pose="A", scale=1.1), ".glb"),
    ("blender-nospine", dict(style="blender", scale=0.8, arm_scale=1.3), ".bvh"),
)


def _times(fn, repeats: int) -> tuple[float, float]:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    motion = walk(seconds=args.seconds, turn_deg=180.0)
    print(f"clip: {args.seconds:g} s, {motion.num_frames} frames @ {motion.fps:g} fps; torch threads {args.threads}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw, ext in CHARACTERS:
            path = write_character(make_character(**kw), Path(tmp) / f"{name}{ext}")
            ch = read_character(path)
            jm = map_joints(ch)
            best, med = _times(lambda ch=ch, jm=jm: retarget(motion, ch, jm), args.repeats)
            out = Path(tmp) / f"out_{name}{ext}"
            fbest, fmed = _times(lambda p=path, o=out: retarget_to_file(motion, p, o), args.repeats)
            flag = "ok" if med < TARGET_S else "SLOW"
            print(f"{name:16s} {ch.num_joints:3d} joints  retarget best {best:.3f} s median {med:.3f} s  "
                  f"read+map+retarget+write {ext} best {fbest:.3f} s median {fmed:.3f} s  {flag} (target < {TARGET_S:g} s)")


if __name__ == "__main__":
    main()
