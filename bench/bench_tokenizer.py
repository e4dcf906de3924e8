"""Tokenizer speed: training steps/s and peak memory for the ``small`` and ``paper`` configs, and the latency of
encode + decode of a 10 s clip (200 frames; target < 50 ms).

    .venv/bin/python bench/bench_tokenizer.py [--configs small paper] [--steps 5] [--threads 2] [--device cpu]

Each training measurement runs in its own subprocess, so the peak resident memory (CPU) or the peak allocated
memory (CUDA) belongs to that configuration alone. Random valid pose codes and random features stand in for
data; the numbers depend only on the shapes.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import torch

# codes per category in category order (official code)
SIZES = [18] * 4 + [10] * 18 + [3] * 6 + [3] * 16 + [3] * 9 + [3] * 13 + [2] * 4


def random_pose(b: int, tl: int, device) -> torch.Tensor:
    out = torch.zeros(b, tl, sum(SIZES), device=device)
    start = 0
    for n in SIZES:
        out.scatter_(-1, (start + torch.randint(0, n, (b, tl), device=device)).unsqueeze(-1), 1.0)
        start += n
    return out


def _train_worker(config: str, backend: str, steps: int, threads: int, device: str) -> dict:
    from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
    from pgr2m.training.tokenizer import TRAIN_CONFIGS

    torch.set_num_threads(threads)
    dev = torch.device(device)
    tcfg = TRAIN_CONFIGS[config]
    torch.manual_seed(0)
    model = Tokenizer(tokenizer_config(config, backend)).to(dev).train()
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, betas=tcfg.betas)
    b = tcfg.batch_size
    motion = torch.randn(b, 64, 263, device=dev)
    pose = random_pose(b, 16, dev)

    def step() -> None:
        out = model(motion, pose, drop_residual=False)
        opt.zero_grad()
        out.loss.backward()
        opt.step()

    step()  # warm-up (codebook init, allocator)
    if dev.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    peak = (torch.cuda.max_memory_allocated() / 2**20 if dev.type == "cuda"
            else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    return {"config": config, "backend": backend, "batch": b, "params": model.num_parameters(),
            "steps_per_s": steps / dt, "windows_per_s": steps * b / dt, "peak_mib": peak,
            "hour_steps": int(3600 * steps / dt), "preset_steps": tcfg.steps}


def _latency(config: str, threads: int, device: str, repeats: int = 20) -> dict:
    from pgr2m.model.tokenizer import Tokenizer, tokenizer_config

    torch.set_num_threads(threads)
    dev = torch.device(device)
    torch.manual_seed(0)
    model = Tokenizer(tokenizer_config(config)).to(dev)
    model.train()
    model(torch.randn(8, 64, 263, device=dev), random_pose(8, 16, dev))  # initialise the codebooks
    model.eval()
    motion = torch.randn(1, 200, 263, device=dev)
    pose = random_pose(1, 50, dev)
    times = []
    with torch.inference_mode():
        for i in range(repeats + 3):
            t0 = time.perf_counter()
            codes = model.encode(motion, pose)
            model.decode(codes.pose, codes.residual_indices)
            if dev.type == "cuda":
                torch.cuda.synchronize()
            if i >= 3:
                times.append(time.perf_counter() - t0)
    times.sort()
    return {"config": config, "median_ms": 1000 * times[len(times) // 2], "min_ms": 1000 * times[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=["small", "paper"])
    ap.add_argument("--backends", nargs="+", default=["pgr2m", "como"])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--worker", nargs=2, metavar=("CONFIG", "BACKEND"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(_train_worker(*args.worker, args.steps, args.threads, args.device)))
        return
    print(f"device {args.device}, {args.threads} threads, torch {torch.__version__}")
    print(f"{'config':<7} {'backend':<6} {'batch':>5} {'params':>11} {'steps/s':>8} {'windows/s':>9} "
          f"{'peak MiB':>9} {'steps/h':>8} {'preset':>7}")
    for config in args.configs:
        for backend in args.backends:
            steps = args.steps if config != "paper" else max(1, min(args.steps, 2))
            cmd = [sys.executable, __file__, "--worker", config, backend, "--steps", str(steps),
                   "--threads", str(args.threads), "--device", args.device]
            r = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
            print(f"{r['config']:<7} {r['backend']:<6} {r['batch']:>5} {r['params']:>11,} {r['steps_per_s']:>8.2f} "
                  f"{r['windows_per_s']:>9.1f} {r['peak_mib']:>9.0f} {r['hour_steps']:>8} {r['preset_steps']:>7}")
    for config in args.configs:
        r = _latency(config, args.threads, args.device)
        ok = "OK" if r["median_ms"] < 50 else "over the 50 ms target"
        print(f"encode + decode, 200 frames (10 s), {config}: median {r['median_ms']:.1f} ms, "
              f"min {r['min_ms']:.1f} ms ({ok})")


if __name__ == "__main__":
    main()
