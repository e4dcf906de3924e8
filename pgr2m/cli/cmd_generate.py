"""``pgr2m generate``: text → Motion ``.npz`` files with a trained model.

    pgr2m generate "a person waves the right hand" --model RUN [--backend pgr2m|como] [--seconds 4]
                   [--seed 0] [--n 3] [--prompts prompts.txt] [--no-cleanup] --out DIR
    pgr2m generate --timeline "0-4: a person walks forward; 4-7: a person bows" --out DIR    (one long shot)

Writes ``DIR/<number>_<slug>_s<seed>.npz`` per motion and ``DIR/generate.json`` (one record per run, each with
one record per file: text, seed, backend, model hash, frames). A folder that already holds outputs is appended
to (numbers continue after the highest, the log keeps every run); ``--overwrite`` replaces its earlier outputs
instead (:mod:`pgr2m.cli.run_log`). Every output is written atomically.
Motions are cleaned up (:mod:`pgr2m.cleanup`: planted feet, a floor at y = 0, no jitter) unless
``--no-cleanup``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pgr2m.cli.thread_args import add_precision_argument, add_threads_argument
from pgr2m.errors import InputError
from pgr2m.files import file_stem


def _prompts(args: argparse.Namespace) -> list[str]:
    if args.timeline:                                  # each --timeline is one shot (pgr2m.pipeline.shots)
        if args.text or args.prompts or args.seconds is not None:
            raise InputError("--timeline gives the prompts and their times; drop TEXT, --prompts and --seconds")
        return list(args.timeline)
    texts = list(args.text or [])
    if args.prompts:
        path = Path(args.prompts)
        if not path.is_file():
            raise InputError(f"{path}: prompt file not found (expected a text file, one prompt per line)")
        try:
            raw = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not UTF-8 text (byte {exc.start}); expected a UTF-8 prompt file") from None
        texts += [ln.strip() for ln in raw.splitlines()
                  if ln.strip() and not ln.lstrip().startswith("#")]
    if not texts:
        raise InputError("no prompt: give TEXT arguments or --prompts FILE")
    if any(not t.strip() for t in texts):               # refused before the output folder is made
        raise InputError("an empty prompt: each TEXT must say something (e.g. 'a person walks forward')")
    return texts


_LOGGED = ("model", "backend", "seconds", "seed", "n", "greedy", "temperature", "guidance", "precision")


def _shots(args: argparse.Namespace, model, timeline: str) -> list:
    from pgr2m.cleanup import CleanupConfig
    from pgr2m.pipeline.shots import generate_shot

    return [generate_shot(timeline, model, backend=args.backend, seed=args.seed + k, greedy=args.greedy,
                          temperature=args.temperature, precision=args.precision, guidance=args.guidance,
                          refine_guidance=args.refine_guidance, threads=args.threads,
                          cleanup=None if args.no_cleanup else CleanupConfig())
            for k in range(args.n)]


def run(args: argparse.Namespace) -> int:
    """Run ``pgr2m generate`` with the parsed ``args``; return the exit status."""
    from pgr2m.cli.run_log import RunLog
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.generate import check_seconds
    from pgr2m.pipeline.text_to_motion import TextToMotionModel, check_guidance, check_refine_guidance

    texts = _prompts(args)
    if args.timeline:               # a malformed timeline is refused before the output folder is made
        from pgr2m.pipeline.timeline import parse_timeline

        for t in texts:
            parse_timeline(t)
    model = TextToMotionModel.load(resolve_model_arg(args.model), precision=args.precision)
    default_guidance = check_guidance(model, args.guidance)   # refused before anything is made; logged below
    check_seconds(model, args.seconds)                        # (before --overwrite removes anything)
    args.refine_guidance = check_refine_guidance(model, args.refine_guidance)
    if args.strict_vocabulary:      # every prompt checked here, once, before the output folder is touched
        from pgr2m.pipeline.generate import vocabulary_matches
        from pgr2m.pipeline.timeline import parse_timeline

        asked = [seg.text for t in texts for seg in parse_timeline(t)] if args.timeline else texts
        vocabulary_matches(model, list(dict.fromkeys(asked)), args.backend, strict=True)
    options = {k: getattr(args, k) for k in _LOGGED}
    options["guidance"] = default_guidance        # a prompt of an action with a measured guidance: its own, per motion
    if args.refine_guidance != 1.0:                        # only then: other run logs keep their form
        options["refine_guidance"] = args.refine_guidance
    log = RunLog.open(args.out, options, overwrite=args.overwrite, count=len(texts))
    if log.recovered and not args.overwrite:       # (with --overwrite they are among the outputs it replaces)
        print(f"{args.out}: {len(log.recovered)} motion(s) of an interrupted run were not in its generate.json; "
              f"listed them as run {_run_of(log, log.recovered[0])} ({log.recovered[0]}"
              f"{' …' if len(log.recovered) > 1 else ''})")
    try:
        return _run_into(args, log, texts, model)
    except BaseException:                 # nothing half-done: this run's files go, what it replaced comes back
        log.restore()
        raise


#: a prompt (or timeline) longer than this is cut on the command line (generate.json keeps it whole)
SHOWN_TEXT = 100


def _run_of(log, name: str) -> int:
    """Return the index of the run in ``log`` that lists file ``name``."""
    return next(i for i, r in enumerate(log.runs) if any(m.get("file") == name for m in r.get("motions", [])))


def _run_into(args: argparse.Namespace, log, texts: list[str], model) -> int:
    from tqdm import tqdm

    from pgr2m.cleanup import CleanupConfig
    from pgr2m.pipeline.generate import generate

    out, records = log.folder, log.run["motions"]
    bar = tqdm(total=len(texts) * args.n, desc="generate", unit="motion", disable=args.quiet or len(texts) * args.n < 2)
    chunk = 32  # motions in flight: each chunk is written before the next is made (seeds are per motion)
    for i, text in enumerate(texts):
        for k0 in ([0] if args.timeline else range(0, args.n, chunk)):
            motions = (_shots(args, model, text) if args.timeline else
                       generate(text, model, backend=args.backend, seconds=args.seconds, seed=args.seed + k0,
                                n=min(chunk, args.n - k0), greedy=args.greedy, temperature=args.temperature,
                                guidance=args.guidance, threads=args.threads, refine_guidance=args.refine_guidance,
                                cleanup=None if args.no_cleanup else CleanupConfig()))
            for m in motions:
                name = f"{log.first_index + i:03d}_{file_stem(text)}_s{m.metadata['seed']}.npz"
                m.save(log.claim(name))
                records.append({"file": name, "frames": int(m.positions.shape[0]), "fps": m.fps,
                                **{k: m.metadata[k] for k in ("text", "seed", "backend", "model_hash", "precision",
                                                              "tokens", "guidance")},
                                **{k: m.metadata[k] for k in ("vocabulary", "timeline", "measured_seconds")
                                   if k in m.metadata}})
                bar.update(1)
    bar.close()
    log.save()
    if log.replaced:
        print(f"--overwrite: removed {len(log.replaced)} earlier output(s) of {out}")
    for r in records:
        flag = vocabulary_flag(r.get("vocabulary"), r.get("guidance"), r.get("measured_seconds"))
        text = r["text"] if len(r["text"]) <= SHOWN_TEXT else (r["text"][:SHOWN_TEXT - 1] + "…")
        segs = f"  ({len(r['timeline'])} segments)" if r.get("timeline") and text != r["text"] else ""
        print(f"{out / r['file']}  {r['frames']} frames  seed {r['seed']}  {text!r}{segs}{f'  {flag}' if flag else ''}")
        for seg in r.get("timeline") or ():              # a shot: each segment's own flags
            flag = vocabulary_flag(seg.get("vocabulary"), seg.get("guidance"))
            if flag:
                print(f"  {seg['start_s']:g}-{seg['end_s']:g} s {seg['text']!r}  {flag}")
    return 0


def vocabulary_flag(v: dict | None, guidance: float | None = None, seconds: float | None = None) -> str:
    """Return a prompt's vocabulary flag from its match record (``PromptMatch.to_dict``), "" when it is fine.

    "[measured poor: 0 of 20 seeds passed its check]", "[rare in the model's vocabulary: 0.91]" or "[outside the
    model's vocabulary: 0.52]"; with ``guidance`` (the scale it was sampled with) equal to the one measured for its
    action, "[guidance 8, measured for its action: 19 of 20 seeds passed its check]" first (with the ``seconds``
    it was made at, for no --seconds: "[guidance 16 and 4 s, measured for its action: …]")."""
    if v is None:
        return ""
    flags = []
    measured = v.get("measured")
    if v.get("guidance") is not None and guidance == v["guidance"]:
        poor = v["known"] and bool(v.get("rare")) and bool(measured)       # said once, by the flag below
        count = f": {measured['passed']} of {measured['seeds']} seeds passed its check" if measured and not poor \
            else ""
        at = f" and {seconds:g} s" if seconds is not None else ""
        flags.append(f"[guidance {guidance:g}{at}, measured for its action{count}]")
    if not v["known"] or v.get("rare"):
        flags.append(f"[measured poor: {measured['passed']} of {measured['seeds']} seeds passed its check]"
                     if v["known"] and measured else
                     f"[{'rare in' if v['known'] else 'outside'} the model's vocabulary: {v['similarity']:.2f}]")
    return "  ".join(flags)


def register(cli) -> None:
    """Add ``pgr2m generate`` and its options to the command line."""
    p = cli.command("generate", run)
    p.add_argument("text", nargs="*", help="prompt(s); or use --prompts")
    p.add_argument("--prompts", help="text file with one prompt per line ('#' lines are skipped)")
    p.add_argument("--timeline", action="append", metavar="SPEC",
                   help="one continuous shot of any length, e.g. '0-4: a person walks forward; 4-7: a person "
                        "bows' (seconds; repeatable: one shot each)")
    p.add_argument("--model", default=None,
                   help="a 'pgr2m train refine' run, a base run with --backend como, or a model bundle "
                        "(default: the built-in default model)")
    p.add_argument("--backend", choices=("pgr2m", "como"), default="pgr2m",
                   help="pgr2m: pose + residual codes; como: pose codes only")
    p.add_argument("--seconds", type=float, help="fixed length in seconds (default: the model's END decides)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first motion; the k-th uses seed + k")
    p.add_argument("--n", type=int, default=1, help="motions per prompt")
    p.add_argument("--greedy", action="store_true", help="argmax codes instead of sampling")
    p.add_argument("--temperature", type=float, default=1.0, help="sampling temperature (default 1)")
    p.add_argument("--guidance", type=float, default=None,
                   help="classifier-free guidance scale of the base Transformer for every prompt (1: none; "
                        "default: the model's own, 1 unless its model.json sets \"guidance\", or the one its "
                        "vocabulary measured for the prompt's action, see 'pgr2m vocab'; other than 1 needs a base "
                        "trained with --cond-drop)")
    p.add_argument("--refine-guidance", type=float, default=None,
                   help="the same for the refine Transformer's residual codes (default: the model's own, 1 unless "
                        "its model.json sets \"refine_guidance\"; other than 1 needs a refine trained with "
                        "--cond-drop)")
    p.add_argument("--strict-vocabulary", action="store_true",
                   help="refuse (exit 2, nothing written) any prompt the model does not know or was measured to "
                        "do poorly, instead of warning about it")
    p.add_argument("--no-cleanup", action="store_true",
                   help="keep the decoder's raw motion (no foot locking, floor or jitter removal; see 'pgr2m cleanup')")
    p.add_argument("--out", required=True,
                   help="output folder; one that holds earlier outputs is appended to (see --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the folder's earlier outputs (those its generate.json lists) instead of appending")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_argument(p)
    add_precision_argument(p)
