"""Generation throughput: text → joints with the ``small`` Transformers + tokenizer on this machine.

    .venv/bin/python bench/bench_generate.py [--threads 2] [--repeats 3] [--config small] [--text-encoder minilm]

Prints, for 10 s motions (50 pose-code frames, length fixed so that random weights need no END):
* one motion, text → joints (text encoder, base, refine, decoder, recover joints), with and without the KV cache;
* motions/s at batch 1 and 32, with and without the cache;
* the base sampler alone at 50 tokens: cached vs recomputing the prefix every step (the cache speed-up).
Targets (issue 5, CPU, small): one 10 s motion < 1 s; cache ≥ 5× faster than recomputing at that length.
Weights are random: speed does not depend on training.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pgr2m.base_transformer import BASE_CONFIGS, BaseTransformer  # noqa: E402
from pgr2m.generate import TextToMotionModel, generate  # noqa: E402
from pgr2m.refine_transformer import REFINE_CONFIGS, RefineTransformer  # noqa: E402
from pgr2m.text_encoder import HashedBagOfWords, MiniLMEncoder  # noqa: E402
from pgr2m.tokenizer import Tokenizer, tokenizer_config  # noqa: E402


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


def timed_pair(fast, slow, repeats: int) -> tuple[float, float]:
    """Best-of-``repeats`` seconds of two callables, run alternately so load from other processes hits both."""
    fast(), slow()                                          # warm-up
    a, b = [], []
    for _ in range(repeats):
        for fn, out in ((fast, a), (slow, b)):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return min(a), min(b)                                   # least disturbed by other processes


def _generate(model, prompts, seconds, cache, batch):
    return lambda: generate(prompts, model, seconds=seconds, use_cache=cache, batch_size=batch)


def _sample(model, cond, lengths, batch, cache):
    v, m, lb = cond.vectors.expand(batch, -1, -1), cond.mask.expand(batch, -1), lengths.expand(batch)
    return lambda: model.base.sample(v, m, lengths=lb, use_cache=cache)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--config", default="small", choices=("small", "paper", "tiny"))
    ap.add_argument("--text-encoder", default="minilm", choices=("minilm", "hashed"))
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = build(args.config, args.text_encoder)
    n_par = {k: sum(p.numel() for p in m.parameters()) for k, m in
             (("base", model.base), ("refine", model.refine), ("tokenizer", model.tokenizer))}
    print(f"config {args.config}, text encoder {args.text_encoder}, torch threads {args.threads}, "
          f"parameters {n_par}")
    texts = ["a person waves the right hand", "someone walks forward and turns left"]
    fast, slow = timed_pair(_generate(model, texts[0], args.seconds, True, 1),
                            _generate(model, texts[0], args.seconds, False, 1), args.repeats)
    print(f"one {args.seconds:g} s motion, text → joints: cache {fast:.3f} s, no cache {slow:.3f} s")
    for batch in (1, 32):
        prompts = [texts[i % 2] for i in range(batch)]
        fast, slow = timed_pair(_generate(model, prompts, args.seconds, True, batch),
                                _generate(model, prompts, args.seconds, False, batch), max(1, args.repeats - 1))
        print(f"batch {batch:2d}: cache {batch / fast:6.2f} motions/s, no cache {batch / slow:6.2f} motions/s")
    tokens = round(args.seconds * model.fps / 4)
    cond = model.prefix(texts[:1], None, model.base.config)
    lengths = torch.tensor([tokens])
    for batch in (1, 32):
        fast, slow = timed_pair(_sample(model, cond, lengths, batch, True), _sample(model, cond, lengths, batch, False),
                                args.repeats)
        print(f"base sampler, batch {batch:2d}, {tokens} tokens: cache {fast * 1e3:.1f} ms, recompute "
              f"{slow * 1e3:.1f} ms, speed-up ×{slow / fast:.1f}")

if __name__ == "__main__":
    main()
