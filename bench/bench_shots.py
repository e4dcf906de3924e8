"""Long shots: a 30 s, 5-segment timeline as one continuous motion with the built-in (``small``) model.

    .venv/bin/python bench/bench_shots.py [--threads 1] [--repeats 3] [--model default]

Prints, per backend, the wall time (and this process's CPU time, which a loaded machine inflates less) of
:func:`pgr2m.pipeline.shots.generate_shot` — text encoder, base Transformer per chunk with the previous pose
codes as context, refine Transformer, one decode of the whole shot — as the median of ``--repeats`` runs after a
warm-up, and the seam check: peak joint speed within ±4 frames of each seam against the motion's own peak
elsewhere, the root step and heading change across each seam frame. Target (issue 18, CPU, small): < 3 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pgr2m.pipeline.generate import TextToMotionModel  # noqa: E402
from pgr2m.pipeline.shots import generate_shot, seam_report  # noqa: E402

TIMELINE = ("0-6: a person walks forward; 6-12: a person runs forward; 12-18: a person waves the right hand; "
            "18-24: a person walks and turns left; 24-30: a person bows")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", default="default")
    ap.add_argument("--timeline", default=TIMELINE)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = TextToMotionModel.load(args.model)
    print(f"timeline: {args.timeline}")
    print(f"threads {args.threads}, repeats {args.repeats} (medians after one warm-up run)")
    for backend in ("pgr2m", "como"):
        generate_shot(args.timeline, model, backend=backend, seed=1)                     # warm-up
        wall, cpu = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            shot = generate_shot(args.timeline, model, backend=backend, seed=0)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        r = seam_report(shot)
        seconds = shot.positions.shape[0] / shot.fps
        print(f"{backend:6s} {seconds:.1f} s shot ({shot.positions.shape[0]} frames, "
              f"{len(shot.metadata['timeline'])} segments): wall {statistics.median(wall):.2f} s "
              f"(best {min(wall):.2f}), CPU {statistics.median(cpu):.2f} s  [target < 3 s]")
        peaks = ", ".join(f"{p:.2f}" for p in r.seam_peak)
        jumps = ", ".join(f"{j * 100:.1f}" for j in r.root_jump)
        turns = ", ".join(f"{h:.3f}" for h in r.heading_jump)
        print(f"       seams at frames {list(r.seam_frames)}: peak joint speed {peaks} m/s vs the motion's own "
              f"{r.motion_peak:.2f} m/s; root step {jumps} cm (median {r.median_root_step * 100:.1f}); "
              f"heading step {turns} rad (max elsewhere {r.max_heading_step:.3f}) -> "
              f"{'smooth' if r.smooth else 'POP'}")


if __name__ == "__main__":
    main()
