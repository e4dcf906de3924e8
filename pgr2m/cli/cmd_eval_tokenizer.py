"""``pgr2m eval tokenizer``: reconstruction MPJPE with 0…S residual stages, perplexity, orthogonality."""

from __future__ import annotations

import argparse
import json


def _tokenizer_runs(runs: list[str]) -> list[str]:
    """Return the tokenizer runs ``runs`` name.

    A model bundle ("default", or a folder with a model.json) stands for its tokenizer and its CoMo tokenizer
    (``eval tokenizer default`` was refused; its tokenizer/ was not)."""
    from pathlib import Path

    out: list[str] = []
    for run in runs:
        if run == "default" or (Path(run) / "model.json").is_file():
            from pgr2m.pipeline.bundle import resolve_model_arg
            from pgr2m.pipeline.text_to_motion import TextToMotionModel

            sources = TextToMotionModel.load(resolve_model_arg(run)).sources
            out += [str(sources[k]) for k in ("tokenizer", "como_tokenizer") if sources.get(k)]
        else:
            out.append(run)
    return out


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pgr2m.data.dataset import MotionDataset
    from pgr2m.files import write_text_atomic
    from pgr2m.training.tokenizer import (
        evaluate_tokenizer,
        format_eval_table,
        load_tokenizer_run,
        pose_code_parser,
    )

    args.runs = _tokenizer_runs(list(args.runs))
    results, report = [], {}
    for run in tqdm(args.runs, desc="eval", unit="model", disable=args.quiet or len(args.runs) == 1):
        folder, model, norm, convention = load_tokenizer_run(run)
        convention = args.convention or convention
        ds = MotionDataset(args.data, args.split, feature_dim=model.config.feature_dim)
        ev = evaluate_tokenizer(model, ds, pose_code_parser(convention), max_clips=args.max_clips,
                                normalisation=norm)
        name = f"{model.config.backend} {run}"
        results.append((name if len(name) <= 24 else "…" + name[-23:], ev))
        report[str(run)] = {"checkpoint": str(folder), "data": str(args.data), "split": args.split,
                            "pose_convention": convention, **ev.as_dict()}
    print(f"{args.split} split of {args.data}; MPJPE on recovered joints (root-aligned, mm)")
    print(format_eval_table(results))
    if args.json:
        write_text_atomic(args.json, json.dumps(report, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m eval tokenizer`` and its options to the command line."""
    p = cli.subcommand("eval", "tokenizer", "reconstruction table of one or more tokenizer runs", _run)
    p.add_argument("runs", nargs="+", metavar="RUN",
                   help="run folder (uses RUN/best, else RUN/last), a checkpoint folder, an official bundle, or a "
                        "model bundle ('default': the built-in one) for its tokenizer and CoMo tokenizer")
    p.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout")
    p.add_argument("--split", default="val", choices=["train", "val", "test"], help="default: val")
    p.add_argument("--max-clips", type=int, help="evaluate N clips evenly spaced over the split")
    p.add_argument("--convention", choices=["body", "official"],
                   help="pose-parser convention (default: the run's own — 'body' for pgr2m runs, 'official' for "
                        "official bundles)")
    p.add_argument("--json", help="also write the numbers to this JSON file")
    p.add_argument("--quiet", action="store_true")
