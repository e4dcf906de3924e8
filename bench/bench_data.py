"""Benchmark: BVH import throughput (clips/s) and feature extraction speed (frames/s).

    .venv/bin/python bench/bench_data.py [--shared ../shared] [--clips 200] [--workers 2]

Uses the Bandai Namco archive from ../shared when present (the real files), else procedural clips written as BVH.
Target (issue 2): the whole Bandai Namco import (2,911 files, mirrored) in under 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _clips(shared: Path, n: int, dst: Path) -> str:
    arch = shared / "data" / "bandai-namco" / "bandai-namco-2.tar.xz"
    if arch.exists():
        with tarfile.open(arch) as tar:
            k = 0
            for m in tar:
                if m.name.endswith(".bvh"):
                    (dst / Path(m.name).name).write_bytes(tar.extractfile(m).read())
                    k += 1
                    if k >= n:
                        break
        return f"{k} Bandai Namco clips"
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.procedural import walk

    for i in range(n):
        (dst / f"dataset-2_walk_normal_{i:03d}.bvh").write_text(
            bandai_namco_bvh(walk(seconds=4.0 + (i % 5), fps=30.0).positions))
    return f"{n} procedural clips"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared"))
    ap.add_argument("--clips", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from pgr2m.data.features import features_to_joints, joints_to_features
    from pgr2m.data.importer import import_bvh
    from pgr2m.data.procedural import walk

    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "src"
        src.mkdir()
        what = _clips(Path(args.shared), args.clips, src)
        for workers in sorted({1, args.workers}):
            t = time.perf_counter()
            rep = import_bvh([src], Path(d) / f"out{workers}", "bandai-namco", mirror=True, workers=workers)
            dt = time.perf_counter() - t
            print(f"import-bvh ({what}, mirrored, {workers} worker(s)): {rep.source_files / dt:.1f} files/s, "
                  f"{rep.clips / dt:.1f} clips/s, {rep.frames / dt:.0f} frames/s; "
                  f"projected 2,911 Bandai Namco files: {2911 / (rep.source_files / dt) / 60:.1f} min")

    pos = walk(seconds=10.0).positions
    joints_to_features(pos)
    reps = 20
    t = time.perf_counter()
    for _ in range(reps):
        feats = joints_to_features(pos)
    dt = time.perf_counter() - t
    print(f"joints_to_features: {reps * pos.shape[0] / dt:.0f} frames/s (10 s clip, one thread)")
    t = time.perf_counter()
    for _ in range(reps):
        features_to_joints(feats)
    dt = time.perf_counter() - t
    print(f"features_to_joints: {reps * feats.shape[0] / dt:.0f} frames/s")
    batch = torch.from_numpy(np.repeat(feats[None], 256, 0))
    from pgr2m.data.features import features_to_joints_torch

    t = time.perf_counter()
    features_to_joints_torch(batch)
    dt = time.perf_counter() - t
    print(f"features_to_joints_torch (batch 256): {batch.shape[0] * batch.shape[1] / dt:.0f} frames/s")


if __name__ == "__main__":
    main()
