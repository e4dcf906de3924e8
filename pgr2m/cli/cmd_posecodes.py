"""``pgr2m posecodes MOTION [--frames a:b] [--convention body|official] [--out codes.json|timeline.png]``.

Parses a motion into its 70 pose categories and prints the active codes of every pose-code frame (every 4th
frame at 20 fps, as the models see them). ``--out x.json`` writes one list of code names per frame plus the
bin indices and code ids; ``--out x.png`` draws a categories × time timeline. A motion at another frame rate
is first resampled to 20 fps by linear interpolation of the joint positions (the parser's thresholds assume
HumanML3D's 20 fps clips; the rate only matters for which frames become pose-code frames). ``--frames`` are
the motion's own frames, at its own rate, as in ``pgr2m edit``; the printed frames are the 20 fps ones.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError
from pgr2m.motion import resample_positions

__all__ = ["register", "parse_frames"]


def parse_frames(text: str | None, num_frames: int, fps: float = 20.0) -> tuple[int, int]:
    """``"a:b"`` (either side may be empty) → (start, stop), half-open, checked against ``num_frames`` at ``fps``."""
    if text is None:
        return 0, num_frames
    parts = text.split(":")
    if len(parts) != 2:
        raise InputError(f"--frames {text!r}: expected START:STOP (half-open, e.g. 0:80, 20:, :100)")
    try:
        start = int(parts[0]) if parts[0].strip() else 0
        stop = int(parts[1]) if parts[1].strip() else num_frames
    except ValueError:
        raise InputError(f"--frames {text!r}: START and STOP must be integers (e.g. 0:80)") from None
    if not 0 <= start < stop <= num_frames:
        raise InputError(f"--frames {text!r}: expected 0 <= START < STOP <= {num_frames} (the motion has "
                         f"{num_frames} frames at {fps:g} fps)")
    return start, stop


def _run(args: argparse.Namespace) -> int:
    from pgr2m.data.motion_io import load_motion
    from pgr2m.files import write_text_atomic
    from pgr2m.posecodes import PARSER_FPS
    from pgr2m.posecodes.document import codes_document, document_json, model_frame_codes
    from pgr2m.posecodes.timeline import draw_timeline

    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() not in (".json", ".png"):
        raise InputError(f"--out {out}: expected a .json (code names and bins) or .png (timeline) file")
    motion = load_motion(args.motion, t2m=True)
    if motion.num_joints != 22:
        raise InputError(f"{args.motion}: pose codes need HumanML3D's 22-joint skeleton; this motion has "
                         f"{motion.num_joints} joints")
    positions = motion.positions
    start, stop = parse_frames(args.frames, motion.num_frames, motion.fps)        # the motion's own frames
    if abs(motion.fps - PARSER_FPS) > 1e-6:
        positions = resample_positions(positions, motion.fps, PARSER_FPS)
        r = PARSER_FPS / motion.fps
        own = (start, stop)
        start = min(int(np.floor(start * r + 1e-3)), positions.shape[0] - 1)         # (a 30.00003 fps file)
        stop = min(max(int(np.ceil(stop * r - 1e-3)), start + 1), positions.shape[0])
        print(f"resampled {motion.num_frames} frames at {motion.fps:g} fps to {positions.shape[0]} frames at "
              f"{PARSER_FPS:g} fps" + (f" (frames {own[0]}:{own[1]} are {start}:{stop} there)" if args.frames
                                       else ""), file=sys.stderr)
    track = model_frame_codes(positions, args.convention, start, stop)
    frames, per_frame = track.frames, track.names

    if not args.quiet:
        previous: list[str] | None = None
        for f, row in zip(frames, per_frame, strict=True):
            shown = row if previous is None or not args.changes else [
                n for n, p in zip(row, previous, strict=True) if n != p]
            print(f"frame {f} ({f / PARSER_FPS:.2f} s): " + ("; ".join(shown) or "(no change)"))
            previous = row
    from pgr2m.cli.values import replacing

    was = "" if out is None else replacing(out)
    if out is not None and out.suffix.lower() == ".json":
        write_text_atomic(out, document_json(codes_document(track, str(args.motion))))
        print(f"wrote {out} ({len(frames)} pose-code frames){was}", file=sys.stderr)
    elif out is not None:
        title = f"{Path(args.motion).name}: pose codes ({args.convention} convention), frames {start}:{stop}"
        draw_timeline(track.codes.bins, out, frames=frames, fps=PARSER_FPS, convention=args.convention, title=title)
        print(f"wrote {out} ({len(frames)} pose-code frames){was}", file=sys.stderr)
    return 0


def register(cli) -> None:
    """Add ``pgr2m posecodes`` and its options to the command line."""
    p = cli.command("posecodes", _run)
    p.add_argument("motion", metavar="MOTION", help="a motion file (.npz, joints/features .npy, .bvh)")
    p.add_argument("--frames", metavar="A:B", help="the motion's own frames A <= f < B, at its own rate "
                                                   "(default: all)")
    p.add_argument("--convention", choices=("body", "official"), default="body",
                   help="body: labels true of the body (default); official: the official parser's bins "
                        "(180° turn: relX/relZ bin b is body bin 2 - b)")
    p.add_argument("--out", metavar="FILE", help="write codes.json (names, bins, ids) or timeline.png")
    p.add_argument("--changes", action="store_true",
                   help="after the first frame, print only the codes that changed since the previous one")
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the codes")
