"""``pgr2m edit``: change a motion over a span of frames; outside the span it stays the source, exactly.

(A locomotion instruction — "turn left", "walk faster", "stop" — changes where the body goes from the span on:
after the span the source carries on from where the span left it, as the report's ``after_span`` says.)

    pgr2m edit MOTION --frames 20:40 --set "left elbow: straight" [--set ...] --out DIR
    pgr2m edit MOTION --frames 20:40 --instruction "raise the left arm" [--blend 8] --out DIR

MOTION is anything :func:`pgr2m.data.motion_io.load_motion` reads (.npz, joints .npy, features .npy, .bvh) on the
22-joint T2M skeleton, or any BVH with ``--profile NAME`` (retargeted to T2M first, which is said). The frames are
the motion's own, at its own rate. Writes ``DIR/<stem>_edited.npz`` (the edit: same frames and fps as the source),
for a BVH take on another skeleton also ``DIR/<stem>_edited.bvh`` (the edit on the take's own skeleton, in its
units, the frames it kept the file's exactly: :func:`pgr2m.character.onto_take`) and ``DIR/<stem>_edit.json`` (the
report: max change outside the span, seam speeds, each asked change's effect), the span cleaned up
(:mod:`pgr2m.cleanup`, the other frames kept bit-identical) unless ``--no-cleanup``; ``--diagnostics`` also writes
PGR²M's decodings of the source and edited codes. The vocabulary is in docs/editing.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pgr2m.cli.thread_args import add_precision_argument, add_threads_argument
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
    """Run ``pgr2m edit`` with the parsed ``args``; return the exit status."""
    from pgr2m.data.motion_io import load_motion
    from pgr2m.geometry.skeleton import T2M
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.edit import edit, on_rig
    from pgr2m.pipeline.text_to_motion import TextToMotionModel

    if not args.set and not args.instruction:
        raise InputError("nothing to edit: give --set '<category>: <label>' and/or --instruction TEXT")
    motion = load_motion(args.motion, t2m=not args.profile)  # a known rig is retargeted by joint names
    if args.profile and sorted(motion.joint_names) == sorted(T2M.joint_names):
        print(f"{args.motion} is on the 22 T2M joints already: --profile {args.profile} is not used")
    elif args.profile:
        from dataclasses import replace

        from pgr2m.data.motion_io import to_t2m
        from pgr2m.data.retarget import load_profile

        profile = load_profile(args.profile)
        # the file's units and up axis were converted on reading: the profile maps the joints
        moved = on_rig(to_t2m(motion, str(args.motion), profile=profile))
        motion = replace(moved, metadata={**moved.metadata, "retargeted": profile.name})
        print(f"retargeted {args.motion} to the 22 T2M joints with profile {profile.name!r} "
              f"({motion.num_frames} frames at {motion.fps:g} fps)")
    frames = _frames(args.frames)                     # the asked edit is checked first, then the outputs
    if args.instruction:
        from pgr2m.pipeline.instructions import parse_instruction

        parse_instruction(args.instruction)
    for spec in args.set or ():
        from pgr2m.posecodes.editing import parse_edit_spec

        parse_edit_spec(spec)
    stem = Path(args.motion).stem
    out = Path(args.out)
    names = [f"{stem}_edited.npz", f"{stem}_edit.json"]
    names += [f"{stem}_edited.bvh"] if Path(args.motion).suffix.lower() == ".bvh" else []
    names += [f"{stem}_reconstruction.npz", f"{stem}_decoded.npz"] if args.diagnostics else []
    there = [n for n in names if (out / n).exists()]
    if there and not args.overwrite:                  # refused before any work: nothing is replaced silently
        raise InputError(f"--out {out}: {there[0]} is there already (an earlier edit of a motion named {stem!r}); "
                         "give --overwrite to replace it, or another --out")
    model = TextToMotionModel.load(resolve_model_arg(args.model), precision=args.precision)
    res = edit(motion, model, frames=frames, changes=args.set or (),
               instruction=args.instruction, text=args.text, residual=args.residual, seed=args.seed,
               greedy=not args.sample, blend=args.blend, threads=args.threads, cleanup=not args.no_cleanup,
               strict_vocabulary=args.strict_vocabulary)
    out.mkdir(parents=True, exist_ok=True)
    res.motion.save(out / f"{stem}_edited.npz")
    if args.diagnostics:
        for name, m in (("reconstruction", res.reconstruction), ("decoded", res.decoded)):
            if m is not None:
                m.save(out / f"{stem}_{name}.npz")
    write_text_atomic(out / f"{stem}_edit.json", json.dumps(
        {"report": res.report.as_dict(), "edit": res.motion.metadata["edit"]}, indent=1) + "\n")
    v = res.motion.metadata["edit"].get("vocabulary")
    if v is not None and not v["known"]:
        print(f"warning: --text {args.text!r} is outside the model's vocabulary (nearest training caption "
              f"{v['nearest'][0][0]!r}, similarity {v['similarity']:.2f} < {v['threshold']:.2f})")
    print(res.report.summary())
    print(f"wrote {out / (stem + '_edited.npz')}")
    if Path(args.motion).suffix.lower() == ".bvh":
        _onto_take(args.motion, motion, res.motion, out / f"{stem}_edited.bvh", res.source_time)
    return 0


def _onto_take(path: str, given, edited, out: Path, source_time=None) -> None:
    """Write the edit of a BVH take on the take's own skeleton too, its kept frames the file's exactly.

    ``given``: the T2M motion the edit was made from (the take retargeted by joint names or a profile). A take
    already on the T2M joints needs nothing more (``pgr2m export`` writes it); a skeleton the character mapping
    does not know is said, and only the .npz is written. ``source_time``: the take's frame each frame shows (an
    edit that re-timed it)."""
    from pgr2m.character import onto_take, read_character
    from pgr2m.character.writers import write_on_own_file
    from pgr2m.data.motion_io import load_motion
    from pgr2m.geometry.skeleton import T2M

    take = load_motion(path)
    if sorted(take.joint_names) == sorted(T2M.joint_names):
        return
    try:
        character = read_character(path)
        on = onto_take(edited, take, character, given=given, take_time=source_time)
        write_on_own_file(on, character, out)
    except InputError as exc:
        print(f"not written on the take's own skeleton ({exc}); export the .npz with --character {path}")
        return
    print(f"wrote {out} (on the take's own skeleton: its {on.metadata['on_take']['kept_frames']} frames the edit "
          "kept are the file's)")


def register(cli) -> None:
    """Add ``pgr2m edit`` and its options to the command line."""
    p = cli.command("edit", run)
    p.add_argument("motion", help="motion file (.npz, joints/features .npy, .bvh)")
    p.add_argument("--model", default=None,
                   help="a 'pgr2m train refine' run or a model bundle (default: the built-in default model)")
    p.add_argument("--frames", help="START:STOP frames of the motion to edit, half-open, at its own rate "
                                    "(default: the whole motion)")
    p.add_argument("--blend", type=int, default=None, metavar="FRAMES",
                   help="transition frames inside the span at each seam (default: 0.3 s, lengthened until no "
                        "seam is faster than the motion's own peak joint speed)")
    p.add_argument("--profile", help="retarget profile for a motion not on the T2M skeleton (e.g. a raw BVH)")
    p.add_argument("--diagnostics", action="store_true",
                   help="also write PGR²M's decodings of the source codes and the edited codes")
    p.add_argument("--set", action="append", metavar="SPEC",
                   help="'<category>: <label>', e.g. 'left elbow: straight' (repeatable; made after --instruction's "
                        "moves, so it wins)")
    p.add_argument("--instruction", help="rule-based instruction, e.g. 'bend the knees more' (docs/editing.md)")
    p.add_argument("--text", help="caption for the refine Transformer (default: the motion's own text)")
    p.add_argument("--residual", choices=("refine", "keep", "drop"), default="refine",
                   help="PGR²M's residual codes inside the span (reported): refine (re-predict; default), keep "
                        "(source), drop (pose codes only, as the official notebook)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample", action="store_true", help="sample residual codes instead of argmax")
    p.add_argument("--strict-vocabulary", action="store_true",
                   help="refuse (exit 2, nothing written) a --text the model does not know or was measured to do "
                        "poorly, instead of warning about it")
    p.add_argument("--no-cleanup", action="store_true",
                   help="leave the edited span as made (no foot locking, floor or jitter removal inside it; "
                        "outside the span the motion is always the source)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier edit's outputs of the same name in --out (default: refuse)")
    add_threads_argument(p)
    add_precision_argument(p)
