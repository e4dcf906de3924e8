"""Long shots: a 30 s, 5-segment timeline as one continuous motion with the built-in (``small``) model.

    .venv/bin/python bench/bench_shots.py [--threads 1] [--repeats 3] [--model default]

Prints, per backend, the wall time (and this process's CPU time, which a loaded machine inflates less) of
:func:`pgr2m.pipeline.shots.generate_shot` — text encoder, base Transformer per chunk with the previous pose
codes as context, refine Transformer, one decode of the whole shot — as the median of ``--repeats`` runs after a
warm-up, and the seam check: peak joint speed within ±4 frames of each seam against the motion's own peak
elsewhere, the root step and heading change across each seam frame. Target (issue 18, CPU, small): < 3 s.

    .venv/bin/python bench/bench_shots.py --matrix [--seeds 5] [--context 0,4]

``--matrix``: whether each segment does its prompt. Two-segment shots "0-5: A; 5-10: B" for 5 first prompts ×
6 second ones (A ≠ B, 25 pairs) × seeds, per backend and context at a new prompt (``ShotConfig.seam_context_tokens``): how
many pass the probe suite's check (``bench/bench_probes.py``) of A over its frames and of B over its frames
after its first second, and how many seams are no faster than the motion elsewhere (``seam_report``); then the
5-segment timeline above with every segment checked the same way.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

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
    ap.add_argument("--matrix", action="store_true", help="check each segment's prompt (see above)")
    ap.add_argument("--seeds", type=int, default=5, help="--matrix: seeds 0 … N − 1")
    ap.add_argument("--context", default="0,4", help="--matrix: context lengths to compare (pose-code frames)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = TextToMotionModel.load(args.model)
    if args.matrix:
        _matrix(model, args)
        return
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


FIRST = ("a person walks forward", "a person runs forward", "a person waves the right hand", "a person bows",
         "a person walks and turns left")
SECOND = ("a person waves the right hand", "a person raises both hands", "a person bows", "a person runs forward",
          "a person walks forward", "a person walks and turns left")


def _matrix(model: TextToMotionModel, args: argparse.Namespace) -> None:
    import logging

    import numpy as np
    from bench_probes import PROBES

    from pgr2m.pipeline.shots import ShotConfig, parse_timeline

    logging.getLogger("pgr2m").setLevel(logging.ERROR)
    check = {p.prompt: p for p in PROBES}
    skip = int(round(model.fps))                         # B's first second: the change from A
    for backend in ("pgr2m", "como"):
        for ctx in (int(c) for c in args.context.split(",")):
            cfg = ShotConfig(seam_context_tokens=ctx)
            a_ok = b_ok = smooth = n = 0
            for a in FIRST:
                for b in SECOND:
                    if a == b:
                        continue
                    for seed in range(args.seeds):
                        m = generate_shot(f"0-5: {a}; 5-10: {b}", model, backend=backend, seed=seed, config=cfg)
                        p, f = m.positions.astype(np.float64), int(m.metadata["timeline"][1]["frames"][0])
                        a_ok += check[a].passes(check[a].measure(p[:f]))
                        b_ok += check[b].passes(check[b].measure(p[f + skip:]))
                        smooth += seam_report(m).smooth
                        n += 1
            segs = [0] * len(parse_timeline(args.timeline))
            for seed in range(args.seeds):
                m = generate_shot(args.timeline, model, backend=backend, seed=seed, config=cfg)
                p = m.positions.astype(np.float64)
                for i, rec in enumerate(m.metadata["timeline"]):
                    lo, hi = rec["frames"]
                    probe = check.get(rec["text"])
                    segs[i] += bool(probe and probe.passes(probe.measure(p[lo + (skip if i else 0): hi])))
            print(f"{backend:6s} context {ctx}: pairs — first {a_ok}/{n}, second {b_ok}/{n}, seams smooth "
                  f"{smooth}/{n}; the 5-segment timeline, each segment: "
                  + ", ".join(f"{k}/{args.seeds}" for k in segs), flush=True)


if __name__ == "__main__":
    main()
