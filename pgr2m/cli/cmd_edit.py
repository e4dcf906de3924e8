"""``pgr2m edit``: change a motion's pose codes over a span of frames, keep the rest.

    pgr2m edit MOTION --model RUN --frames 20:40 --set "left elbow: straight" [--set ...] --out DIR
    pgr2m edit MOTION --model RUN --frames 20:40 --instruction "raise the left arm" --out DIR

MOTION is anything :func:`pgr2m.data.motion_io.load_motion` reads (.npz, joints .npy, features .npy, .bvh).
Writes ``DIR/<stem>_edited.npz`` (the edit), ``DIR/<stem>_reconstruction.npz`` (the source codes decoded the
same way) and ``DIR/<stem>_edit.json`` (the report), both cleaned up (:mod:`pgr2m.cleanup`) unless
``--no-cleanup``. The vocabulary is in docs/editing.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from pgr2m.cli.thread_args import add_threads_argument
from pgr2m.errors import InputError
from pgr2m.files import write_text_atomic


def _frames(spec: str | None) -> tuple[int, int] | None:
    if spec is None:
        return None
    try:
        a, b = spec.split(":")
        return int(a), int(b)
    except ValueError:
        raise InputError(f"--frames {spec!r}: expected START:STOP motion frames, e.g. 20:40") from None


def run(args: argparse.Namespace) -> int:
    from pgr2m.data.motion_io import load_motion
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.edit import edit
    from pgr2m.pipeline.generate import TextToMotionModel

    if not args.set and not args.instruction:
        raise InputError("nothing to edit: give --set '<category>: <label>' and/or --instruction TEXT")
    motion = load_motion(args.motion)
    model = TextToMotionModel.load(resolve_model_arg(args.model))
    res = edit(motion, model, frames=_frames(args.frames), changes=args.set or (),
               instruction=args.instruction, text=args.text, residual=args.residual, seed=args.seed,
               greedy=not args.sample, threads=args.threads)
    edited, reconstruction = res.motion, res.reconstruction
    if not args.no_cleanup:
        from pgr2m.cleanup import cleanup_motion

        edited, reconstruction = cleanup_motion(edited).motion, cleanup_motion(reconstruction).motion
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(args.motion).stem
    edited.save(out / f"{stem}_edited.npz")
    reconstruction.save(out / f"{stem}_reconstruction.npz")
    write_text_atomic(out / f"{stem}_edit.json", json.dumps(
        {"report": dataclasses.asdict(res.report), "edit": res.motion.metadata["edit"]}, indent=1) + "\n")
    v = res.motion.metadata["edit"].get("vocabulary")
    if v is not None and not v["known"]:
        print(f"warning: --text {args.text!r} is outside the model's vocabulary (nearest training caption "
              f"{v['nearest'][0][0]!r}, similarity {v['similarity']:.2f} < {v['threshold']:.2f})")
    print(res.report.summary())
    print(f"wrote {out / (stem + '_edited.npz')}")
    return 0


def register(cli) -> None:
    p = cli.command("edit", run)
    p.add_argument("motion", help="motion file (.npz, joints/features .npy, .bvh)")
    p.add_argument("--model", default=None,
                   help="a 'pgr2m train refine' run or a model bundle (default: the built-in default model)")
    p.add_argument("--frames", help="START:STOP motion frames to edit (default: the whole motion)")
    p.add_argument("--set", action="append", metavar="SPEC",
                   help="'<category>: <label>', e.g. 'left elbow: straight' (repeatable)")
    p.add_argument("--instruction", help="rule-based instruction, e.g. 'bend the knees more' (docs/editing.md)")
    p.add_argument("--text", help="caption for the refine Transformer (default: the motion's own text)")
    p.add_argument("--residual", choices=("refine", "keep", "drop"), default="refine",
                   help="residual codes inside the span: refine (re-predict; default), keep (source), "
                        "drop (pose codes only, as the official notebook)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample", action="store_true", help="sample residual codes instead of argmax")
    p.add_argument("--no-cleanup", action="store_true",
                   help="write the decoded motions as they are (no foot locking, floor or jitter removal)")
    p.add_argument("--out", required=True, help="output folder")
    add_threads_argument(p)
