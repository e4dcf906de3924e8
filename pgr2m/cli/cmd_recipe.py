"""``pgr2m recipe run|check|list``: declarative batch recipes (figures, comparisons, galleries).

pgr2m recipe run recipes/fig5.toml --out figs/ [--workers N] [--shard i/N] [--force]
pgr2m recipe check recipes/fig5.toml        # validate only
pgr2m recipe list recipes/fig5.toml [--shard i/N]
"""

from __future__ import annotations

import argparse
import os

from pgr2m.cli.cmd_generate import vocabulary_flag
from pgr2m.cli.thread_args import add_precision_argument, add_threads_argument

__all__ = ["register"]


def _shard(args: argparse.Namespace) -> tuple[int, int]:
    from pgr2m.recipe import parse_shard

    return parse_shard(args.shard) if args.shard else (0, 1)


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pgr2m.recipe import load_recipe, run_recipe, shard_jobs

    recipe = load_recipe(args.recipe)
    shard = _shard(args)
    jobs = shard_jobs(recipe.jobs, shard)
    counts = {"done": 0, "skipped": 0}
    unknown: list[str] = []
    with tqdm(total=len(jobs), unit="job", desc=recipe.name) as bar:

        def progress(res) -> None:
            counts[res.status] += 1
            for text, v in (res.record or {}).get("vocabulary", {}).items():
                flag = vocabulary_flag(v)               # the flag generate prints beside a file
                if flag:
                    unknown.append(f"warning: {res.name}: prompt {text!r} {flag} (nearest training caption "
                                   f"{v['nearest'][0][0]!r})")
            bar.set_postfix_str(f"{res.name}: {res.status}")
            bar.update(1)

        run_recipe(recipe, args.out, workers=args.workers, shard=shard, force=args.force, progress=progress,
                   threads=args.threads, precision=args.precision, strict_vocabulary=args.strict_vocabulary)
    for line in unknown:
        print(line)
    print(
        f"{recipe.name}: {counts['done']} job(s) made, {counts['skipped']} up to date, shard "
        f"{shard[0]}/{shard[1]}; manifest: {os.path.join(args.out, 'manifest.json')}"
    )
    return 0


def _check(args: argparse.Namespace) -> int:
    from pgr2m.recipe import load_recipe

    recipe = load_recipe(args.recipe)
    print(f"{args.recipe}: ok, {len(recipe.jobs)} job(s)")
    return 0


def _list(args: argparse.Namespace) -> int:
    from pgr2m.recipe import load_recipe, shard_jobs

    recipe = load_recipe(args.recipe)
    for job in shard_jobs(recipe.jobs, _shard(args)):
        sources = ", ".join(f"{t.label} ({t.source})" for t in job.tracks)
        print(f"{job.name}: {sources} → {', '.join(job.options['outputs'])}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m recipe run / check / list`` and their options to the command line."""
    p = cli.subcommand(
        "recipe", "run", "run a recipe's jobs (validated first, finished outputs skipped)", _run
    )
    p.add_argument("recipe", help="a recipe .toml (see recipes/)")
    p.add_argument("--out", "-o", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--shard", help="run only shard i of N (i/N, 0-based), e.g. $SLURM_ARRAY_TASK_ID/8")
    p.add_argument("--force", action="store_true", help="remake outputs even when they are up to date (also: run "
                   "into a folder that holds another recipe's outputs)")
    p.add_argument("--strict-vocabulary", action="store_true",
                   help="refuse the run (exit 2, nothing made) if a prompt is one its model does not know or was "
                        "measured to do poorly, instead of warning about it")
    add_threads_argument(p)
    add_precision_argument(p, default=None)
    p = cli.subcommand("recipe", "check", "validate a recipe without running it", _check)
    p.add_argument("recipe")
    p = cli.subcommand("recipe", "list", "list a recipe's jobs (of one shard)", _list)
    p.add_argument("recipe")
    p.add_argument("--shard")
