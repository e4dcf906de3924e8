"""Generation throughput: text → joints with the ``small`` Transformers + tokenizer on this machine.

    .venv/bin/python bench/bench_generate.py [--threads N] [--repeats 3] [--config small]
        [--text-encoder minilm] [--cpu-time] [--only-base]

Prints, for 10 s motions (50 pose-code frames, length fixed so that random weights need no END):
* one motion, text → joints (text encoder, base, refine, decoder, recover joints), with and without the
  KV cache;
* motions/s at batch 1 and 32, with and without the cache;
* one base step at 50 tokens, batch 1 and 32: the cached step (one new row against the cached prefix) vs
  recomputing the prefix (the whole forward pass that predicts the same row) — the per-step speed-up;
* the base sampler alone at 50 tokens: cached vs recomputing the prefix every step (end-to-end speed-up);
* the one-row matrix–vector products of a cached step (the base model's Linear shapes): torch's
  ``F.linear`` vs :class:`~pgr2m.model.blocks.StepLinear` (NumPy's BLAS), which a batch-1 step uses.
Speed-ups are the ratio of the medians of runs alternated in one process (and of the best runs); on a
loaded machine ``--cpu-time`` times the CPU time of this process instead of the wall clock (use one thread).
Targets (issue 5, CPU, small): one 10 s motion < 1 s; cache ≥ 5× faster than recomputing at that length.
Weights are random: speed does not depend on training. ``--threads`` defaults to OMP_NUM_THREADS, else 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pgr2m.model.base_transformer import (  # noqa: E402
    BASE_CONFIGS,
    NUM_CODES,
    TOKEN_DIM,
    BaseTransformer,
    project_to_codes,
)
from pgr2m.model.blocks import StepLinear  # noqa: E402
from pgr2m.model.refine_transformer import REFINE_CONFIGS, RefineTransformer  # noqa: E402
from pgr2m.model.text_encoder import HashedBagOfWords, MiniLMEncoder  # noqa: E402
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config  # noqa: E402
from pgr2m.pipeline.generate import TextToMotionModel, generate  # noqa: E402


def build(config: str, text_encoder: str) -> TextToMotionModel:
    torch.manual_seed(0)
    enc = MiniLMEncoder() if text_encoder == "minilm" else HashedBagOfWords(384)
    tok = Tokenizer(tokenizer_config(config))
    base = BaseTransformer(dataclasses.replace(BASE_CONFIGS[config], cond_dim=enc.dim))
    refine = RefineTransformer(dataclasses.replace(
        REFINE_CONFIGS[config], cond_dim=enc.dim, cond_len=base.config.cond_len, width=base.config.width,
        num_stages=tok.config.num_stages, codebook_size=tok.config.codebook_size))
    f = tok.config.feature_dim
    return TextToMotionModel(tokenizer=tok, base=base, refine=refine, text_encoder=enc, mean=np.zeros(f),
                             std=np.full(f, 0.05))


CLOCK = time.perf_counter


def timed_runs(fast, slow, repeats: int) -> tuple[list[float], list[float]]:
    """Seconds of ``repeats`` runs of two callables, alternated so load from other processes hits both."""
    fast(), slow()                                          # warm-up
    a, b = [], []
    for _ in range(repeats):
        for fn, out in ((fast, a), (slow, b)):
            t0 = CLOCK()
            fn()
            out.append(CLOCK() - t0)
    return a, b


def timed_pair(fast, slow, repeats: int) -> tuple[float, float]:
    """Best-of-``repeats`` seconds of two callables (the runs least disturbed by other processes)."""
    a, b = timed_runs(fast, slow, repeats)
    return min(a), min(b)


def speed_up(fast: list[float], slow: list[float]) -> str:
    """"×median (best ×best)": the ratio of the median times, and of the best times."""
    return f"×{statistics.median(slow) / statistics.median(fast):.1f} (best ×{min(slow) / min(fast):.1f})"


def _generate(model, prompts, seconds, cache, batch):
    return lambda: generate(prompts, model, seconds=seconds, use_cache=cache, batch_size=batch)


def _sample(model, cond, lengths, batch, cache):
    v, m, lb = cond.vectors.expand(batch, -1, -1), cond.mask.expand(batch, -1), lengths.expand(batch)
    return lambda: model.base.sample(v, m, lengths=lb, use_cache=cache)


def _steps(base: BaseTransformer, cond, tokens: int, batch: int, inner: int):
    """(cached, recompute) callables, each ``inner`` times the work that predicts row ``tokens − 1``: the
    cached step feeds row tokens − 2 against a cache holding the prefix and rows < tokens − 2 (the cache is
    rewound before each step); the recompute is the forward pass over the prefix and rows < tokens − 1."""
    v, m = cond.vectors.expand(batch, -1, -1).contiguous(), cond.mask.expand(batch, -1).contiguous()
    rows = torch.zeros(batch, tokens - 1, TOKEN_DIM)
    g = torch.Generator().manual_seed(0)
    rows[..., :NUM_CODES] = project_to_codes(torch.randn(batch, tokens - 1, NUM_CODES, generator=g))
    with torch.inference_mode():                             # as BaseTransformer.sample
        cache, _ = base.start_cache(v, m)
        for t in range(tokens - 2):
            base.step_cache(cache, rows[:, t])
    at = cache.length

    @torch.inference_mode()
    def cached():
        for _ in range(inner):
            cache.length = at
            base.step_cache(cache, rows[:, tokens - 2])

    @torch.inference_mode()
    def recompute():
        for _ in range(inner):
            base(v, m, rows)

    return cached, recompute


def gemv_lines(base: BaseTransformer, repeats: int) -> list[str]:
    """Median µs of one row (B = 1) through each distinct Linear shape of a base step: torch vs StepLinear."""
    w = base.blocks[0].step_weights()
    shapes = {"query/key/value": w.qkv, "attention out": w.proj, "MLP in": w.fc, "MLP out": w.out,
              "head": StepLinear.of(base.head.weight)}
    lines, inner = [], 200
    for name, lin in shapes.items():
        x = torch.randn(1, lin.weight.shape[1])

        @torch.inference_mode()
        def numpy_path(lin=lin, x=x):
            for _ in range(inner):
                lin(x)

        @torch.inference_mode()
        def torch_path(lin=lin, x=x):
            for _ in range(inner):
                torch.nn.functional.linear(x, lin.weight, lin.bias)

        fast, slow = timed_runs(numpy_path, torch_path, 3 * repeats)
        lines.append(f"one-row product {name} {tuple(lin.weight.shape)}: StepLinear (NumPy) "
                     f"{statistics.median(fast) / inner * 1e6:.1f} µs, torch F.linear "
                     f"{statistics.median(slow) / inner * 1e6:.1f} µs, {speed_up(fast, slow)}")
    return lines


def main() -> None:
    global CLOCK
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 2)))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--config", default="small", choices=("small", "paper", "tiny"))
    ap.add_argument("--text-encoder", default="minilm", choices=("minilm", "hashed"))
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cpu-time", action="store_true", help="CPU seconds of this process, not wall clock")
    ap.add_argument("--only-base", action="store_true", help="only the base step and sampler lines")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.cpu_time:
        CLOCK = time.process_time
    model = build(args.config, args.text_encoder)
    n_par = {k: sum(p.numel() for p in m.parameters()) for k, m in
             (("base", model.base), ("refine", model.refine), ("tokenizer", model.tokenizer))}
    print(f"config {args.config}, text encoder {args.text_encoder}, torch threads {args.threads}, "
          f"parameters {n_par}, {'CPU' if args.cpu_time else 'wall-clock'} time, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    texts = ["a person waves the right hand", "someone walks forward and turns left"]
    if not args.only_base:
        fast, slow = timed_pair(_generate(model, texts[0], args.seconds, True, 1),
                                _generate(model, texts[0], args.seconds, False, 1), args.repeats)
        print(f"one {args.seconds:g} s motion, text → joints: cache {fast:.3f} s, no cache {slow:.3f} s")
        for batch in (1, 32):
            prompts = [texts[i % 2] for i in range(batch)]
            fast, slow = timed_pair(_generate(model, prompts, args.seconds, True, batch),
                                    _generate(model, prompts, args.seconds, False, batch),
                                    max(1, args.repeats - 1))
            print(f"batch {batch:2d}: cache {batch / fast:6.2f} motions/s, "
                  f"no cache {batch / slow:6.2f} motions/s")
    tokens = round(args.seconds * model.fps / 4)
    cond = model.prefix(texts[:1], None, model.base.config)
    for batch, inner in ((1, 10), (32, 1)):
        fast, slow = timed_runs(*_steps(model.base, cond, tokens, batch, inner), 3 * args.repeats)
        print(f"base step, batch {batch:2d}, at {tokens} tokens: "
              f"cache {statistics.median(fast) / inner * 1e3:.2f} ms, "
              f"recompute {statistics.median(slow) / inner * 1e3:.2f} ms (medians), "
              f"speed-up {speed_up(fast, slow)}")
    lengths = torch.tensor([tokens])
    for batch in (1, 32):
        fast, slow = timed_runs(_sample(model, cond, lengths, batch, True),
                                _sample(model, cond, lengths, batch, False), args.repeats)
        print(f"base sampler, batch {batch:2d}, {tokens} tokens: "
              f"cache {statistics.median(fast) * 1e3:.1f} ms, recompute {statistics.median(slow) * 1e3:.1f} ms "
              f"(medians), speed-up {speed_up(fast, slow)}")
    for line in gemv_lines(model.base, args.repeats):
        print(line)


if __name__ == "__main__":
    main()
