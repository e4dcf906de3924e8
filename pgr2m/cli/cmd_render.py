"""``pgr2m render MOTION... --out x.mp4|x.gif|x.png``: comparison movies, stills and filmstrips.

MOTION is a file :func:`pgr2m.data.motion_io.load_motion` reads (.npz, .npy, .bvh) or ``procedural:NAME`` for a
built-in clip (walk, wave, squat).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pgr2m.errors import InputError

__all__ = ["register", "load_motion_arg", "parse_size"]


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT`` (e.g. 640x480) into (width, height)."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    return w, h


def load_motion_arg(text: str):
    """Load a motion file, or make ``procedural:walk`` / ``procedural:wave`` / ``procedural:squat``."""
    from pgr2m.data.procedural import PROCEDURAL_CLIPS

    if text.startswith("procedural:"):
        name = text.split(":", 1)[1]
        if name not in PROCEDURAL_CLIPS:
            raise InputError(
                f"{text}: unknown procedural clip; expected one of {', '.join(PROCEDURAL_CLIPS)}"
            )
        return PROCEDURAL_CLIPS[name]()
    from pgr2m.data.motion_io import load_motion

    return load_motion(text)


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pgr2m.data.retarget import part_aliases
    from pgr2m.render import (
        RenderConfig,
        StageConfig,
        Track,
        camera_config,
        expand_parts,
        parse_span,
        render_to_file,
        select_backend,
    )
    from pgr2m.render.compose import num_output_frames

    out_suffix = Path(args.out).suffix.lower()
    if out_suffix not in (".mp4", ".gif", ".png"):  # before loading or rendering anything
        raise InputError(f"{args.out}: unknown output type {out_suffix or '(none)'}; expected .mp4, .gif or .png")
    motions = [load_motion_arg(m) for m in args.motions]
    labels = list(args.labels or [])
    if labels and len(labels) != len(motions):
        raise InputError(f"--labels: got {len(labels)} labels for {len(motions)} motions")
    if not labels:
        labels = [
            str(m.metadata.get("backend") or (Path(str(m.metadata["source"])).name if m.metadata.get("source")
                                              else Path(a).stem))            # a file's name, not its whole path
            for m, a in zip(motions, args.motions, strict=True)
        ]
        if len(set(labels)) < len(labels):
            labels = [Path(a).stem.replace("procedural:", "") for a in args.motions]
    highlight_names = [h for part in (args.highlight or []) for h in part.split(",")]
    tracks = []
    for i, (m, label) in enumerate(zip(motions, labels, strict=True)):
        hl = expand_parts(highlight_names, m.joint_names, part_aliases(m.joint_names))
        if args.highlight_only_last and i < len(motions) - 1:
            hl = frozenset()
        tracks.append(Track(m, label, hl, trail=args.trail))
    w, h = parse_size(args.size)
    config = RenderConfig(
        width=w,
        height=h,
        fps=args.fps,
        layout=args.layout,
        camera=camera_config(args.camera),
        stage=StageConfig(shadows=not args.no_shadows),
        backend=args.backend,
        captions=not args.no_captions,
        filmstrip_poses=args.poses,
        still_frame=args.frame,
        workers=args.workers,
    )
    caption = list(args.caption or [])
    if not caption and not args.no_captions:
        texts = {str(m.metadata.get("text", "")) for m in motions}
        if len(texts) == 1 and "" not in texts:
            caption = [f"\u201c{texts.pop()}\u201d"]
    span = parse_span(args.span) if args.span else None
    out = Path(args.out)
    from pgr2m.cli.values import replacing

    was = replacing(out)
    if out.suffix.lower() == ".png":
        res = render_to_file(tracks, out, config, caption, span)
    else:
        config.validate()
        select_backend(config.backend)  # a missing renderer fails here, before the progress bar starts
        _, n = num_output_frames(tracks, config)
        with tqdm(total=n, unit="frame", desc=out.name, leave=False) as bar:
            res = render_to_file(tracks, out, config, caption, span, progress=bar.update)
    extra = f", {res.frames} frames, {res.seconds:.2f} s at {res.fps:g} fps" if res.frames > 1 else ""
    print(f"wrote {res.path}{extra}{was}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m render`` and its options to the command line."""
    p = cli.command("render", _run)
    p.add_argument(
        "motions",
        nargs="+",
        metavar="MOTION",
        help="motion files (.npz/.npy/.bvh) or procedural:walk|wave|squat",
    )
    p.add_argument("--out", "-o", required=True, help="output .mp4, .gif or .png")
    p.add_argument("--layout", choices=("grid", "overlay", "filmstrip"), default="grid")
    p.add_argument("--labels", nargs="+", help="one label per motion (default: backend or file name)")
    p.add_argument(
        "--highlight",
        action="append",
        metavar="JOINTS",
        help="joints or body parts to tint (comma separated: arms, left_leg, right_wrist …)",
    )
    p.add_argument("--highlight-only-last", action="store_true", help="tint only the last motion (the edit)")
    p.add_argument("--span", metavar="A:B", help="mark frames A..B-1 (of the first motion) on the timeline")
    p.add_argument(
        "--camera",
        choices=("auto", "fixed", "follow", "orbit", "front", "side", "three-quarter", "top"),
        default="auto",
        help="path: auto (follow when the figures travel more than 3 m, else fixed), fixed, follow, orbit; or a "
             "view, framed as auto: front, side (the body's left: a bow in profile), three-quarter (the "
             "default view), top",
    )
    p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (default 640x480)")
    p.add_argument("--fps", type=float, help="output frame rate (default: the first motion's)")
    p.add_argument("--caption", action="append", help="caption line (repeatable; default: the shared prompt)")
    p.add_argument("--no-captions", action="store_true", help="no captions and no clock")
    p.add_argument("--no-shadows", action="store_true")
    p.add_argument("--trail", action="store_true", help="draw the root's path on the floor")
    p.add_argument(
        "--workers",
        type=int,
        help="processes that render a movie's frames between them (default: 2 when a core is idle, from 80 frames; "
        "the frames are the same whatever the count)",
    )
    p.add_argument("--poses", type=int, default=6, help="key poses per filmstrip row (default 6)")
    p.add_argument("--frame", type=int, help="output frame of a grid/overlay PNG (default: the middle)")
    p.add_argument(
        "--backend",
        choices=("auto", "egl", "osmesa"),
        default=None,
        help="OpenGL back end (default auto: EGL, else OSMesa; or $PGR2M_RENDER_BACKEND)",
    )
