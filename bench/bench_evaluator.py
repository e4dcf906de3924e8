"""Evaluator speed: training steps/s per config, motion / text embedding throughput, and the metric functions.

    .venv/bin/python bench/bench_evaluator.py [--configs tiny small paper] [--steps 5] [--threads 1] [--device cpu]

Random features (batch 32, lengths 40–196 frames) and random 384-d token features (12–20 tokens, the MiniLM
width) stand in for data; the numbers depend only on the shapes. The small config's training length in
:func:`pgr2m.training.evaluator.train_evaluator` (2000 steps) was sized from these numbers.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def _batch(b: int, device: torch.device, word_dim: int = 384) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    lengths = torch.randint(10, 50, (b,), generator=g) * 4
    text_lengths = torch.randint(12, 21, (b,), generator=g)
    return {"motion": torch.randn(b, int(lengths.max()), 263, generator=g).to(device), "length": lengths,
            "words": torch.randn(b, int(text_lengths.max()), word_dim, generator=g).to(device),
            "text_length": text_lengths, "text_id": torch.arange(b)}


def bench_training(config: str, steps: int, device: torch.device) -> float:
    from pgr2m.evaluation.evaluator import EVALUATOR_CONFIGS, TextMotionEvaluator, with_text_dims
    from pgr2m.training.evaluator import evaluator_step

    model = TextMotionEvaluator(with_text_dims(EVALUATOR_CONFIGS[config], 384, 0)).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    batch = _batch(32, device)
    for i in range(steps + 1):
        if i == 1:  # the first step warms up allocators and kernels
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
        out = evaluator_step(model, batch, i)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return steps / (time.perf_counter() - t0)


@torch.no_grad()
def bench_embedding(config: str, device: torch.device, repeats: int = 5) -> tuple[float, float]:
    from pgr2m.evaluation.evaluator import EVALUATOR_CONFIGS, TextMotionEvaluator, with_text_dims

    model = TextMotionEvaluator(with_text_dims(EVALUATOR_CONFIGS[config], 384, 0)).to(device).eval()
    batch = _batch(32, device)
    model.embed_motion(batch["motion"], batch["length"])
    t0 = time.perf_counter()
    for _ in range(repeats):
        model.embed_motion(batch["motion"], batch["length"])
    motions = 32 * repeats / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(repeats):
        model.embed_text(batch["words"], batch["text_length"])
    texts = 32 * repeats / (time.perf_counter() - t0)
    return motions, texts


def bench_metrics() -> dict[str, float]:
    from pgr2m.evaluation.protocol import diversity, fid, matching_scores, multimodality

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(864, 512)), rng.normal(size=(864, 512))
    mm = rng.normal(size=(864, 30, 512))
    out = {}
    for name, fn in (("fid 864x512", lambda: fid(a, b)), ("matching 864", lambda: matching_scores(a, b)),
                     ("diversity 300", lambda: diversity(a)),
                     ("multimodality 864x30", lambda: multimodality(mm))):
        t0 = time.perf_counter()
        fn()
        out[name] = (time.perf_counter() - t0) * 1000
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configs", nargs="+", default=["tiny", "small", "paper"])
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"device {device}, {args.threads} thread(s), batch 32, motions 40–196 frames, 12–20 tokens")
    print("| config | train steps/s | motions embedded/s | texts embedded/s |")
    print("|---|---|---|---|")
    for config in args.configs:
        sps = bench_training(config, args.steps, device)
        motions, texts = bench_embedding(config, device)
        print(f"| {config} | {sps:.2f} | {motions:.0f} | {texts:.0f} |")
    for name, ms in bench_metrics().items():
        print(f"{name}: {ms:.1f} ms")


if __name__ == "__main__":
    main()
