"""The clean-up on real BVH files as an animator gets them: one Bandai Namco clip per action, read as they are.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_cleanup_bvh.py [--data ../shared/data/bandai-namco] [--per-action 1]
        [--compare own_foot_shape] [--twice] [--cutoff-hz 0]

``--data``: the folder with the dataset's ``bandai-namco-*.tar.xz`` archives (or of ``.bvh`` files); the first
``--per-action`` clips of each action of each archive (by name) are read straight from it with the BVH reader,
on their own rig (``joint_Root`` on the floor, ``Hips`` travelling), and cleaned with the default
:class:`~pgr2m.cleanup.CleanupConfig` — as ``pgr2m cleanup take.bvh`` does. Each row: the foot measures of
:mod:`pgr2m.evaluation.foot_metrics` before → after (skating: the foot joints' horizontal speed while within 5 cm
of the floor, mean and median; floating: frames with every foot joint over 5 cm), and how far the joints moved
(mean / max). ``--compare FIELD`` adds the same measures with that boolean config field turned off (e.g.
``own_foot_shape``: the heel held and the toe put at the foot's length from it). ``--twice`` adds what a second
clean-up of the cleaned clip moves (mean, 99th percentile and max over its joints and frames): its soft filters
are not a projection, so a second pass is not a no-op (``pgr2m cleanup`` leaves a motion its provenance says
pgr2m cleaned as it is, unless ``--again``).

Nothing is written but a temporary copy of each clip; the archives are read once each (about a minute).
"""

from __future__ import annotations

import argparse
import io
import os
import re
import sys
import tarfile
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]


def one_clip_per_action(data: Path, per_action: int) -> list[tuple[str, str]]:
    """(name, BVH text) for the first ``per_action`` clips (by name) of each action in each archive or folder."""
    out: list[tuple[str, str]] = []
    for src in sorted(data.glob("*.tar.xz")) or [data]:
        found: dict[str, str] = {}
        if src.is_dir():
            found = {f.name: f.read_text() for f in sorted(src.glob("*.bvh"))}
        else:
            with tarfile.open(src) as tar:                        # one pass: an xz archive does not seek
                for member in tar:
                    if member.isfile() and member.name.endswith(".bvh"):
                        found[Path(member.name).name] = io.TextIOWrapper(tar.extractfile(member)).read()
        seen: dict[str, int] = {}
        for name in sorted(found):
            match = re.match(r"(dataset-\d+)_([^_]+)_", name)
            key = match.group(0) if match else name
            if seen.get(key, 0) < per_action:
                seen[key] = seen.get(key, 0) + 1
                out.append((name, found[name]))
    return out


def _row(motion, result) -> tuple[float, ...]:
    report = result.report
    b, a = report.before, report.after
    hands = [j for j, n in enumerate(motion.joint_names) if "hand" in n.lower() or "wrist" in n.lower()]
    shift = np.array([0.0, result.motion.metadata.get("cleanup", {}).get("floor_shift_m", 0.0), 0.0])
    moved = np.linalg.norm(result.motion.positions[:, hands] + shift - motion.positions[:, hands], axis=-1)
    hand_max = float(moved.max()) if hands else float("nan")
    return (b.skating_mean_mps, a.skating_mean_mps, b.skating_median_mps, a.skating_median_mps,
            b.floating_frames, a.floating_frames, report.changed_mean_m, report.changed_max_m, a.penetration_max_m,
            hand_max)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "bandai-namco")
    p.add_argument("--per-action", type=int, default=1)
    p.add_argument("--compare", help="a boolean CleanupConfig field to turn off for a second set of columns")
    p.add_argument("--twice", action="store_true", help="add what a second clean-up moves")
    p.add_argument("--cutoff-hz", type=float, help="the clean-up's low-pass cutoff (default: CleanupConfig's; 0: none)")
    args = p.parse_args()
    if not args.data.exists():
        print(f"{args.data}: no such folder (expected the Bandai Namco archives; pass --data)", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.data.bvh import read_bvh

    base = CleanupConfig() if args.cutoff_hz is None else CleanupConfig(cutoff_hz=args.cutoff_hz)
    other = None
    if args.compare:
        if args.compare not in CleanupConfig.__dataclass_fields__ or not isinstance(getattr(base, args.compare),
                                                                                   bool | None):
            print(f"--compare {args.compare}: not a boolean CleanupConfig field", file=sys.stderr)
            return 2
        other = replace(base, **{args.compare: False})
    clips = one_clip_per_action(args.data, args.per_action)
    head = "| clip | skating mean | skating median | floating | moved mean / max | hands moved max | below floor |"
    if other is not None:
        head += f" without {args.compare}: skating mean, median, floating, moved max |"
    if args.twice:
        head += " a second pass moves: mean / p99 / max |"
    print(head)
    print("|" + " --- |" * (head.count("|") - 1))
    rows, rows2, again = [], [], []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in clips:
            path = Path(tmp) / name
            path.write_text(text)
            motion = read_bvh(path).to_motion()
            once = cleanup_motion(motion, base)
            r = _row(motion, once)
            rows.append(r)
            line = (f"| {name[:-4]} | {r[0]:.3f} → {r[1]:.3f} | {r[2]:.3f} → {r[3]:.3f} | {r[4]:.2f} → {r[5]:.2f} | "
                    f"{100 * r[6]:.2f} / {100 * r[7]:.1f} cm | {100 * r[9]:.1f} cm | {100 * r[8]:.1f} cm |")
            if other is not None:
                r2 = _row(motion, cleanup_motion(motion, other))
                rows2.append(r2)
                line += f" {r2[1]:.3f}, {r2[3]:.3f}, {r2[5]:.2f}, {100 * r2[7]:.1f} cm |"
            if args.twice:
                first = once.motion.positions.astype(np.float64)
                d = np.linalg.norm(cleanup_motion(once.motion, base).motion.positions - first, axis=-1)
                again.append((d.mean(), np.percentile(d, 99), d.max()))
                line += f" {1000 * d.mean():.2f} / {1000 * np.percentile(d, 99):.1f} / {1000 * d.max():.1f} mm |"
            print(line, flush=True)

    def summary(rs, tag):
        a = np.array(rs, dtype=np.float64)
        med = lambda k: float(np.nanmedian(a[:, k]))  # noqa: E731
        worse = int(np.sum(a[:, 1] > a[:, 0] + 1e-3))
        print(f"{tag}: median over clips: skating mean {med(0):.3f} → {med(1):.3f}, median {med(2):.3f} → "
              f"{med(3):.3f}; floating {med(4):.2f} → {med(5):.2f}; moved {100 * med(6):.2f} cm (max over clips "
              f"{100 * a[:, 7].max():.1f}; the hands' {100 * np.nanmax(a[:, 9]):.1f}, median "
              f"{100 * np.nanmedian(a[:, 9]):.1f}); clips whose mean skating rose: {worse} of {len(rs)}")

    print()
    summary(rows, "default")
    if rows2:
        summary(rows2, f"without {args.compare}")
    if again:
        a = 1000 * np.array(again)
        print(f"a second pass: median over clips {np.median(a[:, 0]):.2f} mm mean, {np.median(a[:, 1]):.1f} mm at the "
              f"99th percentile; most {a[:, 0].max():.2f} / {a[:, 1].max():.1f} / {a[:, 2].max():.1f} mm")
    print(f"({len(clips)} clips in {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
