"""``pgr2m posecodes MOTION [--frames a:b] [--convention body|official] [--out codes.json|timeline.png]``.

Parses a motion into its 70 pose categories and prints the active codes of every pose-code frame (every 4th
frame at 20 fps, as the models see them). ``--out x.json`` writes one list of code names per frame plus the
bin indices and code ids; ``--out x.png`` draws a categories × time timeline. A motion at another frame rate
is first resampled to 20 fps by linear interpolation of the joint positions (the parser's thresholds assume
HumanML3D's 20 fps clips; the rate only matters for which frames become pose-code frames).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import InputError
from ..motion import resample_positions

__all__ = ["register", "parse_frames"]


def parse_frames(text: str | None, num_frames: int) -> tuple[int, int]:
    """``"a:b"`` (either side may be empty) → (start, stop), half-open, checked against ``num_frames``."""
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
                         f"{num_frames} frames at 20 fps)")
    return start, stop


def _json_text(doc: dict) -> str:
    # one key per line and one frame per line: small and diff-friendly, deterministic
    lines = ["{"]
    items = list(doc.items())
    for k, (key, value) in enumerate(items):
        end = "," if k < len(items) - 1 else ""
        if isinstance(value, list) and value and isinstance(value[0], list):
            rows = [f"    {json.dumps(row, ensure_ascii=False)}" for row in value]
            lines.append(f"  {json.dumps(key)}: [\n" + ",\n".join(rows) + f"\n  ]{end}")
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value, ensure_ascii=False)}{end}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _run(args: argparse.Namespace) -> int:
    from ..files import write_text_atomic
    from ..motion_io import load_motion
    from ..posecodes import CATEGORIES, MODEL_STRIDE, PARSER_FPS, category_names, code_names, parse
    from ..posecodes.timeline import draw_timeline

    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() not in (".json", ".png"):
        raise InputError(f"--out {out}: expected a .json (code names and bins) or .png (timeline) file")
    motion = load_motion(args.motion)
    if motion.num_joints != 22:
        raise InputError(f"{args.motion}: pose codes need HumanML3D's 22-joint skeleton; this motion has "
                         f"{motion.num_joints} joints")
    positions = motion.positions
    if abs(motion.fps - PARSER_FPS) > 1e-6:
        positions = resample_positions(positions, motion.fps, PARSER_FPS)
        print(f"resampled {motion.num_frames} frames at {motion.fps:g} fps to {positions.shape[0]} frames at "
              f"{PARSER_FPS:g} fps", file=sys.stderr)
    start, stop = parse_frames(args.frames, positions.shape[0])
    frames = list(range(start, stop, MODEL_STRIDE))
    codes = parse(positions[frames], convention=args.convention)
    names = code_names(args.convention)
    starts = [c.code_start for c in CATEGORIES]
    bins = codes.bins.tolist()
    ids = [[s + b for s, b in zip(starts, row, strict=True)] for row in bins]
    per_frame = [[names[i] for i in row] for row in ids]

    if not args.quiet:
        previous: list[str] | None = None
        for f, row in zip(frames, per_frame, strict=True):
            shown = row if previous is None or not args.changes else [
                n for n, p in zip(row, previous, strict=True) if n != p]
            print(f"frame {f} ({f / PARSER_FPS:.2f} s): " + ("; ".join(shown) or "(no change)"))
            previous = row
    if out is not None and out.suffix.lower() == ".json":
        doc = {
            "source": str(args.motion),
            "convention": args.convention,
            "fps": PARSER_FPS,
            "stride": MODEL_STRIDE,
            "frames": frames,
            "category_names": category_names(),
            "codes": per_frame,
            "bins": bins,
            "code_ids": ids,
        }
        write_text_atomic(out, _json_text(doc))
        print(f"wrote {out} ({len(frames)} pose-code frames)", file=sys.stderr)
    elif out is not None:
        title = f"{Path(args.motion).name}: pose codes ({args.convention} convention), frames {start}:{stop}"
        draw_timeline(codes.bins, out, frames=frames, fps=PARSER_FPS, convention=args.convention, title=title)
        print(f"wrote {out} ({len(frames)} pose-code frames)", file=sys.stderr)
    return 0


def register(cli) -> None:
    p = cli.command("posecodes", _run)
    p.add_argument("motion", metavar="MOTION", help="a motion file (.npz, joints/features .npy, .bvh)")
    p.add_argument("--frames", metavar="A:B", help="source frames A <= f < B at 20 fps (default: all)")
    p.add_argument("--convention", choices=("body", "official"), default="body",
                   help="body: labels true of the body (default); official: the official parser's bins "
                        "(180° turn: relX/relZ bin b is body bin 2 - b)")
    p.add_argument("--out", metavar="FILE", help="write codes.json (names, bins, ids) or timeline.png")
    p.add_argument("--changes", action="store_true",
                   help="after the first frame, print only the codes that changed since the previous one")
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the codes")
