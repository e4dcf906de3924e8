"""``pgr2m demo``: the main job (what ``./run demo`` runs)."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from pgr2m.recipe.demo import run_demo

    w, _, h = args.size.partition("x")
    report = run_demo(args.out, model=args.model, seconds=args.seconds, seed=args.seed, size=(int(w), int(h)),
                      progress=lambda msg: print(f"[demo] {msg} …", flush=True))
    print(f"\nmodel: {report.model or 'none installed (procedural clips)'}")
    for group, paths in report.outputs.items():
        print(f"{group}:")
        for p in paths:
            print(f"  {report.out / p}")
    for note in report.notes:
        print(f"note: {note}")
    print(f"done in {report.seconds:.1f} s → {report.out}/")
    return 0


def register(cli) -> None:
    """Add ``pgr2m demo`` and its options to the command line."""
    p = cli.command("demo", _run)
    p.add_argument("--out", default="pgr2m-demo", help="output folder (default ./pgr2m-demo)")
    p.add_argument("--model", default=None, help="a trained refine run (default: the built-in default model)")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", default="640x480", help="video size WxH")
