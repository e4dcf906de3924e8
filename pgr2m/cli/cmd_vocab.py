"""``pgr2m vocab``: what a model knows, and how close a prompt is to it.

    pgr2m vocab [--model MODEL] [--json]                       actions × styles, example prompts, the threshold
    pgr2m vocab check "a person jumps" [...] [--model MODEL]   each prompt's nearest training captions
    pgr2m vocab build --data DIR [--model MODEL] [--out DIR]   embed a training split's captions and calibrate

``build`` writes ``vocab.safetensors`` + ``vocab.json`` (:mod:`pgr2m.pipeline.vocabulary`) into ``--out``, by
default the bundle's ``vocab/`` folder, and names it in the bundle's ``model.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pgr2m.errors import InputError
from pgr2m.files import write_text_atomic


def _model(args: argparse.Namespace):
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.text_to_motion import TextToMotionModel

    path = resolve_model_arg(args.model)
    return path, TextToMotionModel.load(path)


def _known(model, path: Path):
    if model.vocabulary is None:
        raise InputError(f"{path}: this model carries no vocabulary; build one with 'pgr2m vocab build --data "
                         "DIR --model MODEL' (DIR: the data it was trained on)")
    return model.vocabulary


def _checked(checks: dict) -> str:
    """Return the action's column: its worst measured check, or "not checked".

    "checked 19/20", "POOR 0/20", or "checked 20/20 at guidance 16" where it was measured at its own guidance.
    """
    if not checks:
        return "not checked"
    worst = min(checks.values(), key=lambda c: c.passed / c.seeds)
    at = f" at guidance {worst.guidance:g}" if worst.guidance is not None else ""
    return f"{'POOR' if worst.poor else 'checked'} {worst.passed}/{worst.seeds}{at}"


def run_list(args: argparse.Namespace) -> int:
    """Run ``pgr2m vocab``: print the model's known actions and styles, its threshold and what was measured."""
    from pgr2m.pipeline.vocabulary import MEASURED_PASS_SHARE

    path, model = _model(args)
    vocab = _known(model, path)
    actions = vocab.actions()
    checks = {a: vocab.action_checks(model.model_hash, args.backend, a) for a in actions}
    if args.json:
        print(json.dumps({"threshold": vocab.threshold, "captions": len(vocab.captions), "source": vocab.source,
                          "backend": args.backend,
                          "actions": {a: {"clips": vocab.action_clips.get(a, 0), "styles": s,
                                          "examples": vocab.examples(a),
                                          "measured": {st: c.to_dict() for st, c in checks[a].items()}}
                                      for a, s in actions.items()}}, indent=1))
        return 0
    print(f"{path}: trained on {vocab.source.get('clips', '?')} clips of {vocab.source.get('data', '?')} "
          f"({vocab.source.get('split', '?')} split), {len(vocab.captions)} distinct captions")
    print(f"a prompt is 'known' when its nearest training caption has cosine similarity ≥ {vocab.threshold:.2f}")
    print()
    for a, styles in actions.items():
        ex = "; ".join(repr(e) for e in vocab.examples(a))
        noun = "style " if len(styles) == 1 else "styles"
        print(f"{a:20s} {vocab.action_clips.get(a, 0):5d} clips  {len(styles):2d} {noun}  {_checked(checks[a]):28s}"
              f"  e.g. {ex}")
    all_styles = sorted({s for st in actions.values() for s in st})
    print(f"\nstyles: {', '.join(all_styles)}")
    if any(checks.values()):
        print(f"checked N/M: of M motions made with {args.backend} for the action's probe prompt, N did what its "
              f"kinematic check asks (bench/bench_probes.py --record); POOR: under {MEASURED_PASS_SHARE:.0%}, "
              "and generate warns about such prompts ('pgr2m vocab check PROMPT' shows the check); at guidance G: "
              "the base Transformer's guidance measured for the action (bench/bench_probes.py --calibrate), which "
              "generate uses for its prompts unless given --guidance")
    else:
        print(f"no checks were measured of this model with {args.backend} (bench/bench_probes.py --record): "
              "rare actions are flagged by their training clips")
    return 0


def run_check(args: argparse.Namespace) -> int:
    """Run ``pgr2m vocab check``: each prompt's nearest training captions and whether it is known."""
    if any(not t.strip() for t in args.text):
        raise InputError("vocab check: an empty prompt; each PROMPT must say something")
    path, model = _model(args)
    vocab = _known(model, path)
    matches = vocab.match(list(args.text), model.text_encoder, k=args.k, backend=args.backend,
                          model_hash=model.model_hash)
    # --strict: a gate for pipelines, as generate --strict-vocabulary refuses (exit 2, each prompt named)
    failed = [m.text for m in matches if not m.known or m.rare] if getattr(args, "strict", False) else []
    if args.json:
        print(json.dumps({m.text: m.to_dict() for m in matches}, indent=1))
    else:
        _print_matches(matches, args.backend)
    if failed:
        raise InputError(f"strict vocabulary: {len(failed)} prompt(s) the model does not know or does poorly: "
                         + " | ".join(repr(t) for t in failed))
    return 0


def _print_matches(matches, backend: str) -> None:
    """Print each prompt's verdict and its nearest captions (``vocab check`` without --json)."""
    for m in matches:
        at = f" at guidance {m.measured.guidance:g}" if m.measured is not None and m.measured.guidance else ""
        of = f" its nearest caption's action ({m.action}, {m.style})" if m.action else " its nearest caption"
        measured = (f"; measured for{of} with {backend}{at}: {m.measured.passed} of {m.measured.seeds} seeds "
                    f"passed '{m.measured.check}'" if m.measured is not None else "")
        if m.guidance is not None:
            measured += f"; generate samples it at guidance {m.guidance:g} (measured for its action)"
        verdict = ("OUTSIDE the vocabulary" if not m.known else
                   f"known, but measured poor{measured}" if m.rare and m.measured is not None else
                   f"known, but rare ({m.action_clips} training clips of {m.action!r}, {m.style_clips} of them "
                   f"{m.style!r})" if m.rare else f"known{measured}")
        print(f"{m.text!r}: {verdict} (similarity {m.similarity:.3f}, threshold {m.threshold:.3f})")
        for cap, sim in m.nearest:
            print(f"    {sim:.3f}  {cap}")


def run_build(args: argparse.Namespace) -> int:
    """Run ``pgr2m vocab build``: embed a training split's captions and calibrate the threshold."""
    from pgr2m.model.checkpoint import load_checkpoint
    from pgr2m.pipeline.vocab_build import (
        IN_DOMAIN_PARAPHRASES,
        OUT_OF_DOMAIN_PROMPTS,
        build_vocabulary,
        calibrate,
        read_split_captions,
    )

    path, model = _model(args)
    out = Path(args.out) if args.out else path / "vocab"
    if (out / "vocab.json").is_file() and not args.overwrite:   # (the built-in model's shipped one, unasked)
        raise InputError(f"{out} holds a vocabulary already (this model's{' built-in' if args.out is None else ''} "
                         "one); give --overwrite to replace it, or --out DIR for a new one")
    # the base Transformer's run says whether clips of 200 frames or more trained it (as windows) or not
    sampling = load_checkpoint(model.sources["base"], verify=False).extra.get("sampling", {})
    windows = sampling.get("long_clips") == "window"
    vocab = build_vocabulary(args.data, model.text_encoder, split=args.split, max_frames=None if windows else 200)
    known = {c.lower() for c in vocab.captions}
    held = set()
    for split in args.held_out:
        try:
            held |= {c for caps in read_split_captions(args.data, split).values() for c in caps}
        except InputError:
            continue
    groups_in = {"held-back captions (" + "+".join(args.held_out) + ")": sorted(held),
                 "in-domain paraphrases": list(IN_DOMAIN_PARAPHRASES)}
    unseen = sorted(c for c in held if c.lower() not in known)
    if unseen:
        groups_in["held-back captions not in train"] = unseen
    calibrate(vocab, model.text_encoder, groups_in, {"out-of-domain prompts": list(OUT_OF_DOMAIN_PROMPTS)})
    kept = ""
    if (out / "vocab.json").is_file():            # checks measured of this very model stay (bench_probes --record)
        from pgr2m.pipeline.vocabulary import Vocabulary

        try:
            earlier = Vocabulary.load(out).measured
        except InputError:
            earlier = {}
        if earlier.get("model_hash") == model.model_hash:
            vocab.measured = earlier
            kept = "; kept the checks measured of this model"
    vocab.save(out)
    bundle = path / "model.json"
    if args.out is None and bundle.is_file():
        parts = json.loads(bundle.read_text())
        parts["vocabulary"] = "vocab"
        write_text_atomic(bundle, json.dumps(parts, indent=2) + "\n")
    print(f"wrote {out}: {len(vocab.captions)} captions of {vocab.source['clips']} clips, threshold "
          f"{vocab.threshold:.3f}{kept}")
    print(f"{'group':40s} {'n':>5s} {'min':>6s} {'median':>6s} {'max':>6s} {'known':>6s}")
    for r in vocab.calibration:
        print(f"{r.group:40s} {r.count:5d} {r.minimum:6.3f} {r.median:6.3f} {r.maximum:6.3f} {r.known:6d}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m vocab`` (list), ``vocab check`` and ``vocab build`` and their options to the command line."""
    p = cli.command("vocab", run_list)
    p.add_argument("--model", default=None, help="a model bundle (default: the built-in default model)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--backend", choices=("pgr2m", "como"), default="pgr2m",
                   help="whose measured checks to list (default pgr2m)")
    sub = p.add_subparsers(dest="vocab_command", metavar="{check,build}", parser_class=type(cli.parser))
    c = sub.add_parser("check", help="each prompt's nearest training captions and whether it is known")
    c.set_defaults(func=run_check)
    c.add_argument("text", nargs="+", help="prompt(s)")
    c.add_argument("--model", default=argparse.SUPPRESS, help="a model bundle (default: the built-in model)")
    c.add_argument("--k", type=int, default=3, help="nearest captions to show (default 3)")
    c.add_argument("--backend", choices=("pgr2m", "como"), default=argparse.SUPPRESS,
                   help="whose measured checks to show (default pgr2m)")
    c.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help="print JSON")
    c.add_argument("--strict", action="store_true",
                   help="exit 2 when any prompt is outside the vocabulary or one the model does poorly (a gate)")
    b = sub.add_parser("build", help="embed a training split's captions with the model's text encoder, calibrate")
    b.set_defaults(func=run_build)
    b.add_argument("--data", required=True, help="the HumanML3D-layout folder the model was trained on")
    b.add_argument("--model", default=argparse.SUPPRESS, help="a model bundle (default: the built-in model)")
    b.add_argument("--split", default="train", help="the training split (default train)")
    b.add_argument("--held-out", nargs="+", default=["val", "test"], help="held-back splits for the calibration")
    b.add_argument("--out", help="output folder (default: the bundle's vocab/, named in its model.json)")
    b.add_argument("--overwrite", action="store_true", help="replace a vocabulary that is there already")
