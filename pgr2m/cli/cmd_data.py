"""``pgr2m data import-bvh`` and ``pgr2m data info``."""

from __future__ import annotations

import argparse
import random
from pathlib import Path

import numpy as np


def _import(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pgr2m.data.importer import import_bvh
    from pgr2m.errors import InputError

    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        # an import writes the dataset's splits and normalisation whole: into a folder with a dataset (or anything
        # else) it replaced them silently and left the earlier clips unlisted (an audit)
        raise InputError(f"--out {out} is not empty; an import writes a whole dataset there (its splits and Mean/Std "
                         "replaced): give an empty or new folder, or --overwrite")
    report = import_bvh(args.sources, args.out, args.profile, mirror=args.mirror, workers=args.workers,
                        progress=lambda it: tqdm(it, desc="import", unit="file", disable=args.quiet))
    print(f"imported {report.clips} clips from {report.source_files} files into {args.out}: "
          f"{report.hours:.2f} h at 20 fps, {report.frames} frames, in {report.seconds_taken:.1f} s")
    print("splits: " + ", ".join(f"{k} {v}" for k, v in report.splits.items()))
    if report.failures:
        print(f"{len(report.failures)} files failed:")
        for src, msg in report.failures:
            print(f"  {msg}" if src in msg else f"  {src}: {msg}")
        return 2                     # an input was malformed (the others are imported): a mistake's status
    return 0


def _info(args: argparse.Namespace) -> int:
    from pgr2m.data.dataset import MotionDataset

    root = Path(args.dir)
    rng = random.Random(0)
    total_frames = 0
    print(f"dataset {root}")
    lengths_all = []
    splits = {}
    for split in ("train", "val", "test"):
        splits[split] = ds = MotionDataset(root, split)
        lengths = ds.lengths()
        lengths_all.append(lengths)
        total_frames += int(lengths.sum())
        print(f"  {split:5s} {len(ds):6d} clips  {lengths.sum() / 20 / 3600:7.2f} h")
    lengths = np.concatenate(lengths_all)
    print(f"  total {len(lengths):6d} clips  {total_frames / 20 / 3600:7.2f} h at 20 fps "
          f"(normalisation: {ds.normalisation})")
    q = np.percentile(lengths, [0, 10, 50, 90, 100]).astype(int)
    print(f"  length in frames: min {q[0]}, p10 {q[1]}, median {q[2]}, p90 {q[3]}, max {q[4]}")
    edges = [0, 40, 64, 100, 200, 400, 10**9]
    hist = np.histogram(lengths, bins=edges)[0]
    labels = ["<40", "40-63", "64-99", "100-199", "200-399", ">=400"]
    print("  histogram: " + ", ".join(f"{lab}: {h}" for lab, h in zip(labels, hist, strict=True)))
    ds = splits["train"]
    print("  text examples:")
    for name in rng.sample(ds.names, min(args.examples, len(ds.names))):
        print(f"    {name}: {ds.captions(name)[0].text}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m data import-bvh`` and ``pgr2m data info`` and their options to the command line."""
    p = cli.subcommand("data", "import-bvh", "import BVH files/folders/archives into the HumanML3D layout",
                       _import)
    p.add_argument("sources", nargs="+", help="BVH files, folders (searched recursively) or .tar/.tar.xz archives")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--profile", default="bandai-namco",
                   help="joint map: bandai-namco, cmu, mixamo, or a JSON file (default bandai-namco)")
    p.add_argument("--mirror", action="store_true", help="add mirrored copies (HumanML3D 'M' clips)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="import into a folder that is not empty")
    p = cli.subcommand("data", "info", "print counts, hours, lengths and text examples of a dataset folder", _info)
    p.add_argument("dir")
    p.add_argument("--examples", type=int, default=5)
