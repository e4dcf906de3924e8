"""``pgr2m eval report``: the committed report (Markdown + PNG plots) from the evaluation JSONs and training runs.

    pgr2m eval report --generation GEN.json --tokenizer TOK.json [--runs NAME=RUN_DIR ...] [--title TEXT]
                      [--notes NOTES.md] [--command "CMD" ...] --out DIR

GEN.json is what ``pgr2m eval generation --out`` writes, TOK.json what ``pgr2m eval tokenizer --json`` writes.
Writes DIR/README.md, DIR/generation.png, DIR/reconstruction.png and (with --runs) DIR/training.png; the same
inputs give byte-identical files. See :mod:`pgr2m.report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _runs(specs: list[str]) -> list[tuple[str, Path]]:
    from pgr2m.errors import InputError

    out = []
    for spec in specs:
        name, sep, folder = spec.partition("=")
        if not sep:
            name, folder = Path(spec).name, spec
        if not name or not folder:
            raise InputError(f"--runs {spec!r}: expected NAME=RUN_DIR (or a run folder)")
        out.append((name, Path(folder)))
    return out


def _run(args: argparse.Namespace) -> int:
    from pgr2m.errors import InputError
    from pgr2m.report import build_report, write_report

    notes = None
    if args.notes:
        path = Path(args.notes)
        if not path.is_file():
            raise InputError(f"{path}: notes file not found (expected a Markdown file for the Discussion)")
        notes = path.read_text(encoding="utf-8")
    report = build_report(args.generation, args.tokenizer, _runs(args.runs or []), title=args.title,
                          commands=args.commands or [], notes=notes, mm_generation=args.mm_generation)
    files = write_report(report, args.out)
    written = [files.markdown, files.generation, files.reconstruction] + ([files.training] if files.training else [])
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def register(cli) -> None:
    """Add ``pgr2m eval report`` and its options to the command line."""
    p = cli.subcommand("eval", "report", "Markdown report with plots: Table I, reconstruction, training curves",
                       _run)
    p.add_argument("--generation", required=True, metavar="GEN.json", help="JSON of 'pgr2m eval generation --out'")
    p.add_argument("--mm-generation", metavar="MM.json",
                   help="JSON of a separate 'pgr2m eval generation --mm' run (e.g. fewer batches): its "
                        "MultiModality fills that column")
    p.add_argument("--tokenizer", required=True, metavar="TOK.json", help="JSON of 'pgr2m eval tokenizer --json'")
    p.add_argument("--runs", nargs="+", metavar="NAME=RUN_DIR",
                   help="training runs to plot (folders with train_log.csv / val_log.csv)")
    p.add_argument("--title", help="report title (default: 'PGR²M vs CoMo on the <split> split')")
    p.add_argument("--notes", metavar="FILE.md", help="Markdown inserted under the Discussion heading")
    p.add_argument("--command", action="append", metavar="CMD", dest="commands",
                   help="a command that made the inputs, written verbatim under 'How this was made' (repeatable)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (README.md and the PNGs)")
