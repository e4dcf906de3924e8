"""``pgr2m eval generation``: FID, R-precision, MM-Dist, Diversity (and MultiModality) of a text-to-motion model.

    pgr2m eval generation --model RUN --evaluator RUN --data DIR [--backend pgr2m como] [--repeats N] [--mm]
                          [--tokenizer RUN ...]   (reconstruction rows, as eval_pg_tokenizer)

The reference protocol (official code): the test split with the evaluation loader's crops, batches of
32 (the remainder left out), 20 passes reported as mean ± 1.96·std/√R, MultiModality from 30 generations per
text and 5 pairs. Prints the table (Markdown) and writes the numbers as JSON, with a ``feet`` block: foot skating,
floor penetration, floating and jitter of the split's clips and of each method's first ``--foot-clips`` motions,
before and after clean-up (:mod:`pgr2m.evaluation.foot_eval`). ``--cleanup`` scores the cleaned motions,
``--rederive`` the same path without the clean-up (its control).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from pgr2m.cli.thread_args import add_precision_argument, add_threads_argument


def _tokenizer_row(run: str, data, feature_dim: int):
    """(name, Reconstructor) for a tokenizer run: its recorded normalisation (else the data's) and convention."""
    from pgr2m.errors import InputError
    from pgr2m.evaluation.protocol import Reconstructor
    from pgr2m.training.tokenizer import load_tokenizer_run

    tok = load_tokenizer_run(run)
    if tok.tokenizer.config.feature_dim != feature_dim:
        raise InputError(f"{run}: the tokenizer reads {tok.tokenizer.config.feature_dim}-d features, the "
                         f"evaluator {feature_dim}-d ones")
    mean, std = tok.normalisation or (data.mean, data.std)
    name = f"{'CoMo' if tok.tokenizer.num_stages == 0 else 'PGR²M'} reconstruction"
    return name, Reconstructor(tok.tokenizer, mean, std, tok.pose_convention)


def _run(args: argparse.Namespace) -> int:
    from pgr2m.data.dataset import MotionDataset
    from pgr2m.errors import InputError
    from pgr2m.evaluation.foot_eval import FootTally, feet_block, real_feet
    from pgr2m.evaluation.matching_samples import MatchingSamples
    from pgr2m.evaluation.protocol import PAPER_PROTOCOL, evaluate_generation, format_table, model_generator
    from pgr2m.files import write_text_atomic
    from pgr2m.interop.loading import load_evaluator
    from pgr2m.pipeline.text_to_motion import TextToMotionModel, check_guidance, check_refine_guidance

    if not args.model and not args.tokenizer:
        raise InputError("nothing to evaluate: pass --model RUN (generation) and/or --tokenizer RUN (reconstruction)")
    evaluator = load_evaluator(args.evaluator, glove=args.glove, meta=args.meta)
    data = MotionDataset(args.data, args.split, feature_dim=evaluator.config.feature_dim)
    jobs = []  # (name, key, generator)
    for run in args.tokenizer or []:
        name, rec = _tokenizer_row(run, data, evaluator.config.feature_dim)
        jobs.append((name, f"reconstruction:{run}", rec))
    model = None
    tallies: dict[str, FootTally] = {}
    if args.model:
        model = TextToMotionModel.load(args.model, precision=args.precision)
        if model.tokenizer.config.feature_dim != evaluator.config.feature_dim:
            raise InputError(f"the model makes {model.tokenizer.config.feature_dim}-d features but the evaluator "
                             f"reads {evaluator.config.feature_dim}-d ones")
        for backend in dict.fromkeys(args.backend):
            gen = model_generator(model, backend, greedy=args.greedy, temperature=args.temperature,
                                  guidance=args.guidance, threads=args.threads,
                                  refine_guidance=args.refine_guidance)
            if args.foot_clips > 0 or args.cleanup or args.rederive:
                gen = tallies[backend] = FootTally(gen, limit=args.foot_clips, apply=args.cleanup,
                                                   rederive=args.rederive)
            jobs.append(({"pgr2m": "PGR²M", "como": "CoMo"}[backend], backend, gen))
    samples = MatchingSamples(data, seed=args.seed)
    protocol = dataclasses.replace(PAPER_PROTOCOL, **({"batch_size": args.batch_size} if args.batch_size else {}))
    results, report = [], {}
    for name, key, gen in jobs:
        mm = args.mm and not key.startswith("reconstruction:")
        ev = evaluate_generation(evaluator, samples, gen, protocol=protocol, repeats=args.repeats, mm=mm,
                                 seed=args.seed, max_batches=args.max_batches, progress=not args.quiet)
        results.append((name, ev))
        report[key] = ev.as_dict()
    first = results[0][1]
    print(f"{args.split} split of {args.data}: {first.samples} pairs per pass, {first.repeats} pass(es); "
          f"evaluator {evaluator.source}")
    print(format_table(results))
    sampling = {"greedy": bool(args.greedy), "temperature": float(args.temperature),
                "guidance": check_guidance(model, args.guidance) if model else args.guidance}
    measured = model.vocabulary.guidance_table(model.model_hash) \
        if model and args.guidance is None and model.vocabulary is not None else {}
    if measured:                                           # as generate samples those captions
        sampling["measured_guidance"] = measured
    refine_guidance = check_refine_guidance(model, args.refine_guidance) if model else 1.0
    if refine_guidance != 1.0:                             # only then: other JSONs keep their form
        sampling["refine_guidance"] = refine_guidance
    doc = {"model": str(args.model) if args.model else None, "model_hash": model.model_hash if model else None,
           "precision": model.precision if model else None,
           "tokenizers": list(args.tokenizer or []), "evaluator": evaluator.source, "data": str(args.data),
           "split": args.split, "seed": args.seed, "mm": bool(args.mm),
           "sampling": sampling,
           "results": report,
           "scored": "cleaned" if args.cleanup else "rederived" if args.rederive else "raw"}
    if tallies:
        doc["feet"] = feet_block(real_feet(data, args.foot_clips), {k: t.summary() for k, t in tallies.items()},
                                 args.cleanup, args.foot_clips)
        for key, block in doc["feet"].items():
            if isinstance(block, dict) and block.get("before"):
                b, a = block["before"], block["after"]
                print(f"feet, {key}: skating in place {b['skating_in_place_mean_mps']:.3f} → "
                      f"{a['skating_in_place_mean_mps']:.3f} m/s, locomotion {b['skating_locomotion_median_mps']:.3f}"
                      f" → {a['skating_locomotion_median_mps']:.3f} m/s, frames > 1 cm below the floor "
                      f"{100 * b['deep_penetration_frames']:.1f} → {100 * a['deep_penetration_frames']:.1f} %, "
                      f"jitter in place {b['jitter_in_place_mps2']:.2f} → {a['jitter_in_place_mps2']:.2f} m/s²")
    write_text_atomic(args.out, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out}")
    return 0


def register(cli) -> None:
    """Add ``pgr2m eval generation`` and its options to the command line."""
    p = cli.subcommand("eval", "generation", "FID / R-precision / MM-Dist / Diversity / MModality of a model", _run)
    p.add_argument("--model", help="a 'train refine' run (PGR²M and CoMo) or a 'train base' run (CoMo only)")
    p.add_argument("--tokenizer", nargs="+", metavar="RUN",
                   help="also score tokenizer reconstructions (GT motion + its pose codes, all residual stages)")
    p.add_argument("--evaluator", required=True,
                   help="a 'train evaluator' run, or an official evaluator folder (needs --glove and --meta)")
    p.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout")
    p.add_argument("--split", default="test", choices=["train", "val", "test"], help="default: test")
    p.add_argument("--backend", nargs="+", default=["pgr2m"], choices=["pgr2m", "como"],
                   help="pgr2m (pose + residual codes) and/or como (pose codes only); default pgr2m")
    p.add_argument("--repeats", type=int, help="passes over the split (default 20, as the paper)")
    p.add_argument("--mm", action="store_true", help="also MultiModality: 30 generations per text (slow)")
    p.add_argument("--max-batches", type=int, help="at most N batches per pass (quick looks)")
    p.add_argument("--batch-size", type=int, help="R-precision batch (default 32, as the reference)")
    p.add_argument("--seed", type=int, default=0, help="seed of the crops, captions and generations (default 0)")
    p.add_argument("--greedy", action="store_true", help="argmax sampling instead of the softmax draw")
    p.add_argument("--temperature", type=float, default=1.0, help="sampling temperature (default 1)")
    p.add_argument("--guidance", type=float, default=None,
                   help="classifier-free guidance scale of the base Transformer for every caption (1: none; "
                        "default: as generate, the model's own — 1 unless its model.json sets \"guidance\" — or the "
                        "one its vocabulary measured for the caption's action; other than 1 needs a base trained "
                        "with --cond-drop)")
    p.add_argument("--refine-guidance", type=float, default=None,
                   help="the same for the refine Transformer (default: the model's own; other than 1 needs a refine "
                        "trained with --cond-drop)")
    p.add_argument("--cleanup", action="store_true",
                   help="score the motions after clean-up (planted feet, floor, no jitter; as 'generate' writes them)")
    p.add_argument("--rederive", action="store_true",
                   help="score features re-derived from the joints without clean-up (the control for --cleanup)")
    p.add_argument("--foot-clips", type=int, default=256,
                   help="foot / floor measures before and after clean-up on the first N motions of each method and "
                        "of the split (default 256; 0: none)")
    p.add_argument("--glove", help="GloVe folder (our_vab_*) for an official evaluator")
    p.add_argument("--meta", help="folder with the official evaluator's mean.npy / std.npy")
    p.add_argument("--out", default="eval_generation.json", help="JSON report (default: eval_generation.json)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_threads_argument(p)
    add_precision_argument(p)
