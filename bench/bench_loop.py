"""A faster pace past the end of real mocap: the motion goes on from its own frames (a loop) or holds its last.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_loop.py [--data ../shared/data/bandai-namco] [--per-action 1]
        [--seconds 2] [--hold] [--free-feet]

Each clip (the first ``--per-action`` of each action of each Bandai Namco archive, as ``bench_cleanup_bvh.py``
picks them) is read as ``pgr2m edit take.bvh`` reads it (retargeted to the T2M joints by their names, on a
rig) and edited with "walk faster" (1.5 ×) over its last ``--seconds``, the clean-up on: the replay needs that
span's length over again past the source's last frame. The columns:

- the loop :func:`pgr2m.pipeline.continuation.find_loop` finds (the frame gone on from, its match: worst joint
  cm / m/s) and whether it was taken, or why not;
- the fastest joint over the loop's first junction (its frame and the fade after it), as the loop is made (what
  :func:`~pgr2m.pipeline.continuation.loop_motion` checks) and after its clean-up, against the source's peak
  joint speed;
- the median foot skating over the half second after that junction (cleaned) against the source's over the
  frames it replays;
- over the edit's span: how far the root travelled along the floor, the share of frames in which no joint moved
  1 mm (a held frame), the median foot skating (:func:`pgr2m.evaluation.foot_metrics.measure_feet`) against the
  source's over the same frames.

``--hold``: the same with the loop turned off, as before it existed (the replay holds the source's last frame);
``--free-feet``: loops whose junctions do not keep a planted foot put.
Nothing is written but a temporary copy of each clip.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "bandai-namco")
    p.add_argument("--per-action", type=int, default=1)
    p.add_argument("--seconds", type=float, default=2.0, help="the span: the clip's last this long")
    p.add_argument("--hold", action="store_true", help="no loop: the replay holds the source's last frame")
    p.add_argument("--free-feet", action="store_true", help="loops without moving the body to keep a planted foot "
                   "put over the junction's fade")
    args = p.parse_args()
    if not args.data.exists():
        print(f"{args.data}: no such folder (expected the Bandai Namco archives; pass --data)", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_cleanup_bvh import one_clip_per_action

    from pgr2m.cleanup import CleanupConfig
    from pgr2m.data.bvh import read_bvh
    from pgr2m.data.motion_io import to_t2m
    from pgr2m.errors import InputError
    from pgr2m.evaluation.foot_metrics import measure_feet
    from pgr2m.pipeline import continuation
    from pgr2m.pipeline.edit import edit, on_rig
    from pgr2m.pipeline.generate import TextToMotionModel

    if args.hold:
        def refuse(motion, frames, **_):
            raise InputError("the loop is turned off (--hold)")
        continuation.loop_motion = refuse
    if args.free_feet:
        continuation.LOOP_STILL_FOOT_M_S = 0.0
    model = TextToMotionModel.load("default")
    clips = one_clip_per_action(args.data, args.per_action)
    print("| clip | span | loop from (match) | junction / peak | skating after it (source) | span travel | held frames "
          "| skating (source) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in clips:
            path = Path(tmp) / name
            path.write_text(text)
            src = on_rig(to_t2m(read_bvh(path).to_motion(), name))
            t, fps = src.num_frames, src.fps
            a = max(t - int(round(args.seconds * fps)), 1)
            loop = continuation.find_loop(src.positions, fps)
            junction, seam, taken = "–", "–", f"{loop.start} ({100 * loop.pose_m:.1f} cm, {loop.speed_m_s:.2f} m/s)"
            try:
                fast = []
                for cleanup in (None, CleanupConfig(measure=False)):      # as made (what is checked), cleaned
                    ext = continuation.loop_motion(src, max(t - a, int(fps)), cleanup=cleanup)
                    step = np.diff(ext.positions[t - 2:t + int(np.ceil(0.4 * fps)) + 1].astype(np.float64), axis=0)
                    fast.append(np.linalg.norm(step, axis=-1).max() * fps)
                c = ext.metadata["continued"]
                half = int(round(0.5 * fps))          # the half second after the junction, and what it replays
                after = measure_feet(ext.positions[t:t + half], fps).skating_median_mps
                replayed = measure_feet(src.positions[c["loop_from"] + 1:c["loop_from"] + 1 + half], fps)
                seam = f"{after:.3f} ({replayed.skating_median_mps:.3f})"
                taken = (f"{c['loop_from']} ({100 * c['loop_pose_m']:.1f} cm, {c['loop_speed_m_s']:.2f} m/s)"
                         + ("" if c["loop_from"] == loop.start else f", the best {taken} too fast"))
                junction = f"{fast[0]:.2f}, cleaned {fast[1]:.2f}"
            except InputError as exc:
                taken += " not taken: " + str(exc).split(":")[0]
            res = edit(src, model, frames=(a, t), instruction="walk faster", cleanup=True)
            j = res.motion.positions.astype(np.float64)
            s = src.positions.astype(np.float64)
            travel = float(np.linalg.norm(np.diff(j[a - 1:, 0, [0, 2]], axis=0), axis=-1).sum())
            held = float((np.linalg.norm(np.diff(j[a - 1:], axis=0), axis=-1).max(axis=1) < 1e-3).mean())
            skate = measure_feet(j[a:], fps).skating_median_mps
            own = measure_feet(s[a:], fps).skating_median_mps
            peak = float(np.linalg.norm(np.diff(s, axis=0), axis=-1).max() * fps)
            went_on = any("from its own frames" in n for n in res.report.notes)
            rows.append((travel, held, skate, own, went_on))
            print(f"| {name[:-4]} | {a}:{t} | {taken} | {junction} / {peak:.2f} | {seam} | {travel:.2f} m | "
                  f"{100 * held:.0f} % | {skate:.3f} ({own:.3f}) |", flush=True)
    r = np.array(rows, dtype=np.float64)
    looped = r[:, 4] > 0
    print(f"\n{int(looped.sum())} of {len(rows)} clips went on from their own frames; held frames over the span: "
          f"median {100 * np.median(r[:, 1]):.0f} %, mean {100 * r[:, 1].mean():.0f} %; median skating over the span "
          f"{np.nanmedian(r[:, 2]):.3f} m/s (source {np.nanmedian(r[:, 3]):.3f}); "
          f"({len(rows)} clips in {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
