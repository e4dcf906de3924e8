"""Generation at the paper's sizes: per-stage times at batch 1 and 32, on fixed thread counts and the default plan.

    .venv/bin/python bench/bench_paper_config.py [--batch 1 32] [--threads 1 2 auto] [--repeats 3]
        [--precision fp32 int8] [--text-encoder minilm|hashed] [--cpu-time] [--official PATH --official-cmd CMD]

Random weights at the paper's sizes (speed does not depend on training): base Transformer 228M parameters
(18 blocks, width 1024), refine Transformer 80M (6 blocks, width 1024), tokenizer 26M; one 196-frame motion per
prompt (49 pose-code frames, length fixed so that random weights need no END), text → joints through
:func:`pgr2m.pipeline.generate.generate` with its per-stage ``timings`` (text encoder, base, refine, decode,
joint recovery). ``--threads`` lists the settings compared: a number runs every stage on that many threads
(``generate(threads=N)``, the CLI's ``--threads N``), ``auto`` is the default per-stage plan
(:mod:`pgr2m.pipeline.threads`). ``--precision`` lists the precisions of the base and refine Transformers compared
(``generate(precision=…)``: ``fp32``, the default, and ``int8``, :mod:`pgr2m.model.int8`; the int8 copy is made once,
before the runs, and the time that takes is printed). Runs of every (batch, threads, precision) setting are
alternated within each repeat so that load from other processes hits all of them; the script prints medians and
ranges per stage and per motion, and with two precisions the ratio of their medians per stage.

``--official PATH``: also time the official PGR²M code (a checkout at PATH), alternated with ours: ``CMD``
(default: ``bench/official_driver.py`` with this Python, which builds the official models at the paper's sizes
with random weights and runs their generation path) runs in ``PATH`` with ``OMP_NUM_THREADS`` set to each fixed
thread count and ``PGR2M_BENCH_BATCH`` to the batch, and must generate that many 196-frame motions. When it
prints ``official STAGE X s`` lines (the driver does: base, refine, decode, total; imports and model building
excluded, as in ours) those are compared stage by stage; otherwise the command's wall time is the total.
``--cpu-time`` reports this process's CPU time instead of wall time (useful on a shared machine at one thread;
meaningless for ``--official``).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_generate import build  # noqa: E402

from pgr2m.pipeline.generate import generate  # noqa: E402
from pgr2m.pipeline.threads import usable_cores  # noqa: E402

STAGES = ("text_encoder", "base", "refine", "decode", "joints")
SECONDS = 196 / 20.0                 # 196 frames at 20 fps = 49 pose-code frames
PROMPTS = ["a person waves the right hand", "someone walks forward and turns left"]


def _setting(text: str) -> int | None:
    if text == "auto":
        return None
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError("threads must be ≥ 1 or 'auto'")
    return n


def _ours(model, batch: int, threads: int | None, clock) -> dict[str, float]:
    prompts = [PROMPTS[i % 2] for i in range(batch)]
    timings: dict[str, float] = {}
    t0 = clock()
    out = generate(prompts, model, seconds=SECONDS, batch_size=batch, threads=threads, timings=timings)
    assert out[0].metadata["precision"] == model.precision
    timings["total"] = clock() - t0
    assert len(out) == batch and out[0].positions.shape[0] == 196
    return timings


def _official(path: str, cmd: str, batch: int, threads: int) -> dict[str, float]:
    """Run the official code's driver once; return its stage seconds (at least ``total``)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads),
               OPENBLAS_NUM_THREADS=str(threads), PGR2M_BENCH_BATCH=str(batch))
    t0 = time.perf_counter()
    done = subprocess.run(cmd, shell=True, cwd=path, env=env, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    stages = {m.group(1): float(m.group(2)) for m in
              re.finditer(r"^official (\w+) ([0-9.]+) s$", done.stdout, flags=re.MULTILINE)}
    return stages if "total" in stages else {"total": wall}


def _span(values: list[float]) -> str:
    return f"{statistics.median(values):7.2f} ({min(values):.2f}–{max(values):.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    ap.add_argument("--threads", type=_setting, nargs="+", default=[1, 2, None], metavar="N|auto")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--precision", nargs="+", default=["fp32"], choices=("fp32", "int8"),
                    help="precisions of the base and refine Transformers compared (default fp32)")
    ap.add_argument("--text-encoder", default="minilm", choices=("minilm", "hashed"))
    ap.add_argument("--cpu-time", action="store_true", help="CPU seconds of this process, not wall clock")
    ap.add_argument("--official", metavar="PATH", help="an official PGR²M checkout to time alternated with ours")
    ap.add_argument("--official-cmd", metavar="CMD", help="shell command generating PGR2M_BENCH_BATCH motions "
                                                          "(default: bench/official_driver.py)")
    args = ap.parse_args()
    if args.official_cmd and not args.official:
        ap.error("--official-cmd needs --official PATH")
    if args.official and not args.official_cmd:
        driver = Path(__file__).resolve().parent / "official_driver.py"
        args.official_cmd = f"{shlex.quote(sys.executable)} {shlex.quote(str(driver))}"
    clock = time.process_time if args.cpu_time else time.perf_counter
    model = build("paper", args.text_encoder)
    n_par = {k: f"{sum(p.numel() for p in m.parameters()) / 1e6:.1f}M" for k, m in
             (("base", model.base), ("refine", model.refine), ("tokenizer", model.tokenizer))}
    print(f"paper config, text encoder {args.text_encoder}, parameters {n_par}, one 196-frame motion per prompt; "
          f"{'CPU' if args.cpu_time else 'wall-clock'} seconds; {usable_cores()} usable cores; load average "
          f"{os.getloadavg()[0]:.2f}")
    models = {}
    for p in args.precision:
        t0 = time.perf_counter()
        models[p] = model.with_precision(p)
        if p != "fp32":
            print(f"{p} copy of the base and refine Transformers made in {time.perf_counter() - t0:.2f} s")
    settings = [(b, t, p) for b in args.batch for t in args.threads for p in args.precision]
    for m in models.values():
        _ours(m, 1, 1, clock)                                  # warm-up (first-call allocations, text encoder)
    ours: dict[tuple, list[dict[str, float]]] = {s: [] for s in settings}
    theirs: dict[tuple, list[dict[str, float]]] = {}
    for rep in range(args.repeats):
        for b, t, p in settings:
            ours[(b, t, p)].append(_ours(models[p], b, t, clock))
            line = (f"repeat {rep + 1}, batch {b:2d}, threads {t or 'auto'}, {p}: "
                    f"{ours[(b, t, p)][-1]['total']:.2f} s")
            if args.official and t is not None and p == args.precision[0]:
                theirs.setdefault((b, t), []).append(_official(args.official, args.official_cmd, b, t))
                line += f"; official {theirs[(b, t)][-1]['total']:.2f} s"
            print(line + f" (load {os.getloadavg()[0]:.1f})", flush=True)
    print("\nmedian (range) seconds per run, " + ", ".join(STAGES) + ", total, per motion")
    for b, t, p in settings:
        runs = ours[(b, t, p)]
        cells = [_span([r.get(s, 0.0) for r in runs]) for s in STAGES + ("total",)]
        per = _span([r["total"] / b for r in runs])
        line = f"batch {b:2d}, threads {str(t or 'auto'):>4}, {p}: " + " | ".join(cells) + f" | {per}"
        print(line)
        if (b, t) in theirs and p == args.precision[0]:
            off = theirs[(b, t)]
            names = [s for s in STAGES + ("total",) if s in off[0]]
            ratio = statistics.median([r["total"] for r in off]) / statistics.median([r["total"] for r in runs])
            print(f"  official, batch {b:2d}, threads {t}: " + " | ".join(
                f"{s} {_span([r[s] for r in off])}" for s in names) + f" | per motion "
                f"{_span([r['total'] / b for r in off])} | ours ×{ratio:.1f} faster")
    if len(args.precision) > 1:
        ref = args.precision[0]
        print(f"\nspeed-up over {ref} (ratio of medians), " + ", ".join(STAGES) + ", total")
        for b, t, p in settings:
            if p == ref:
                continue
            med = {q: {s: statistics.median([r.get(s, 0.0) for r in ours[(b, t, q)]]) for s in STAGES + ("total",)}
                   for q in (ref, p)}
            print(f"batch {b:2d}, threads {str(t or 'auto'):>4}, {p}: " + " | ".join(
                f"×{med[ref][s] / med[p][s]:.2f}" if med[p][s] > 0 else "–" for s in STAGES + ("total",)))
    print(f"torch {torch.__version__}, load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
