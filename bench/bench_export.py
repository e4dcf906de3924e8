"""Export time per format for a 10 s clip (IK included). Target: under 0.2 s each (issue 6).

    .venv/bin/python bench/bench_export.py [--seconds 10] [--repeats 5] [--target maya]

Prints one line per format: best and median wall time of ``pgr2m.exporters.export`` (IK, rig, writer, atomic file
write) over the repeats, after one warm-up export (imports, first-call caches), and the file size.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch

from pgr2m.data.procedural import walk
from pgr2m.exporters import export, prepare

FORMATS = (".bvh", ".usda", ".usdc", ".usdz", ".glb", ".gltf")
TARGET_S = 0.2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--target", default=None, help="export preset (default: none, native 20 fps)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    motion = walk(seconds=args.seconds, turn_deg=180.0)
    t0 = time.perf_counter()
    rig = prepare(motion, args.target)
    t_rig = time.perf_counter() - t0
    print(
        f"clip: {args.seconds:g} s, {motion.num_frames} frames @ {motion.fps:g} fps, {motion.num_joints} joints; "
        f"target preset: {args.target or 'none'} → {rig.num_frames} frames @ {rig.fps:g} fps; "
        f"torch threads {args.threads}"
    )
    print(
        f"IK + rig alone: {t_rig * 1000:.1f} ms (first call); IK max error {rig.ik_error_m.max() * 1000:.4f} mm"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in FORMATS:
            path = Path(tmp) / f"clip{suffix}"
            export(motion, path, args.target)  # warm-up
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                export(motion, path, args.target)
                times.append(time.perf_counter() - t0)
            best, med = min(times), statistics.median(times)
            flag = "ok" if med < TARGET_S else f"SLOWER than {TARGET_S} s"
            print(
                f"{suffix:6s} best {best * 1000:7.1f} ms  median {med * 1000:7.1f} ms  "
                f"{path.stat().st_size / 1024:8.1f} KiB  {flag}"
            )


if __name__ == "__main__":
    main()
