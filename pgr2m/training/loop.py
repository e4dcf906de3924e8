"""A generic training loop: seeds, schedule, progress, logs, checkpoints, resume, DDP (shared by all models).

A model family supplies a ``step_fn(model, batch, step) -> StepOutput`` (loss + metrics) and optionally a
``validate(model, step) -> dict`` callback; :func:`train` does the rest:

* ``--seed`` determinism: python, numpy and torch RNGs seeded; shuffling is a pure function of (seed, epoch);
  the RNG states are stored in each checkpoint, so a resumed run continues with the same batches and draws;
* AdamW with a linear warm-up then step decay (:func:`learning_rate`, a pure function of the step);
* a tqdm bar; ``train_log.csv`` / ``val_log.csv`` and ``log.jsonl`` (one JSON object per record);
  ``curves.png`` (matplotlib, if installed); everything rewritten atomically;
* checkpoints through :mod:`pgr2m.model.checkpoint`: ``OUT/last`` (+ optimizer state + RNG) every
  ``checkpoint_every`` steps and at the end, ``OUT/best`` whenever the selection metric improves;
* ``resume=True`` continues from ``OUT/last``;
* CUDA when present; DistributedDataParallel when launched by ``torchrun`` (``WORLD_SIZE`` > 1): a
  DistributedSampler shards the data, rank 0 alone logs, validates and writes.
"""

from __future__ import annotations

import logging
import math
import os
import random
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from pgr2m.errors import InputError
from pgr2m.model.checkpoint import (
    is_checkpoint,
    load_checkpoint,
    load_optimizer_state,
    save_checkpoint,
)
from pgr2m.model.config_json import config_from_dict, config_to_dict
from pgr2m.training.train_logs import TrainLogs, scalar

__all__ = ["TrainConfig", "with_steps", "StepOutput", "TrainResult", "DistributedContext", "train", "learning_rate",
           "seed_everything", "distributed_context", "to_device", "rng_state", "restore_rng_state"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings. Defaults: the released tokenizer recipe (official code)."""

    steps: int = 300_000  # total optimiser steps (code: total_iter 300000)
    batch_size: int = 256  # per process (paper Sec. IV-B: 256)
    lr: float = 1e-4  # code and README 1e-4; the paper says 2e-4 — code followed (official code)
    betas: tuple[float, float] = (0.9, 0.99)  # AdamW (code)
    weight_decay: float = 0.0  # code: 0.0
    warmup_steps: int = 1000  # linear warm-up lr·(i+1)/(warmup+1) (paper Sec. IV-B: first 1,000 steps)
    milestones: tuple[int, ...] = (200_000,)  # multiply the LR by gamma at each (code: MultiStepLR [200000])
    gamma: float = 0.05  # code: 0.05
    grad_clip: float = 0.0  # 0 = off (the code does not clip)
    eval_every: int = 1000  # validation period in steps (code: eval_iter 1000)
    log_every: int = 50  # training-log period
    checkpoint_every: int = 1000  # OUT/last period
    seed: int = 123  # code: seed 123
    num_workers: int = 0  # DataLoader workers (0 keeps every draw in the main process: exact resume)


def with_steps(config: TrainConfig, steps: int | None) -> TrainConfig:
    """Return ``config`` run for ``steps`` optimiser steps, the learning-rate schedule keeping its shape.

    Decay milestones stay at the same fractions of the run, warm-up is at most a tenth of it, checkpoints come
    at least once. This is what ``--steps`` means for every pgr2m trainer (None: the recipe as it is).
    """
    if steps is None or steps == config.steps:
        return config
    if steps < 1:
        raise InputError(f"steps must be ≥ 1; got {steps}")
    milestones = tuple(max(1, round(m / config.steps * steps)) for m in config.milestones)
    return replace(config, steps=steps, milestones=milestones,
                   warmup_steps=min(config.warmup_steps, max(1, steps // 10)) if config.warmup_steps else 0,
                   checkpoint_every=min(config.checkpoint_every, steps))


class StepOutput(NamedTuple):
    """What a ``step_fn`` returns: the scalar ``loss`` to back-propagate and scalar ``metrics`` to log."""

    loss: torch.Tensor
    metrics: Mapping[str, float | torch.Tensor]


@dataclass(frozen=True)
class TrainResult:
    """The end of :func:`train`: the step reached, the last train / val metrics, the best selection value."""

    step: int
    train_metrics: dict[str, float]
    val_metrics: dict[str, float]
    best: float | None
    out: Path
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands in a torchrun job (rank 0 of 1 when not distributed)."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        """Whether this is rank 0, the process that logs and writes the run."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """Whether more than one process trains."""
        return self.world_size > 1


# -------------------------------------------------------------------------------------------- helpers

def learning_rate(step: int, cfg: TrainConfig) -> float:
    """LR at 0-based ``step``: lr·(step+1)/(warmup+1) during warm-up, then lr·gamma^(milestones passed)."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / (cfg.warmup_steps + 1)
    return cfg.lr * cfg.gamma ** sum(step >= m for m in cfg.milestones)


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's random number generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if torch.cuda.is_available():
        torch.cuda.manual_seed_all(seed)


def rng_state() -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, JSON) capturing the torch (CPU + CUDA), numpy and python RNGs."""
    tensors = {"rng.torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{i}"] = s
    np_state = np.random.get_state()
    tensors["rng.numpy.keys"] = torch.from_numpy(np.asarray(np_state[1], dtype=np.int64))
    py_version, py_state, py_gauss = random.getstate()
    tensors["rng.python"] = torch.tensor(py_state, dtype=torch.int64)
    meta = {"numpy": [np_state[0], int(np_state[2]), int(np_state[3]), float(np_state[4])],
            "python": [py_version, py_gauss]}
    return tensors, meta


def restore_rng_state(tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any]) -> None:
    """Put back the random number generators' states a checkpoint saved (for an exact resume)."""
    if "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"].to(torch.uint8))
    cuda = sorted(k for k in tensors if k.startswith("rng.cuda."))
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all([tensors[k].to(torch.uint8) for k in cuda])
    if "rng.numpy.keys" in tensors and "numpy" in meta:
        name, pos, has_gauss, gauss = meta["numpy"]
        keys = tensors["rng.numpy.keys"].numpy().astype(np.uint32)
        np.random.set_state((name, keys, int(pos), int(has_gauss), float(gauss)))
    if "rng.python" in tensors and "python" in meta:
        version, gauss = meta["python"]
        random.setstate((version, tuple(int(v) for v in tensors["rng.python"].tolist()), gauss))


def distributed_context() -> DistributedContext:
    """Rank / world / device from the torchrun environment; initialises the process group when needed."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        device = torch.device("cuda", local % max(torch.cuda.device_count(), 1))
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return DistributedContext(rank, world, local, device)


def to_device(batch: Any, device: torch.device) -> Any:
    """Move every tensor inside nested tuples / lists / dicts to ``device``."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, tuple) and hasattr(batch, "_fields"):
        return type(batch)(*(to_device(b, device) for b in batch))
    if isinstance(batch, (list, tuple)):
        return type(batch)(to_device(b, device) for b in batch)
    if isinstance(batch, Mapping):
        return {k: to_device(v, device) for k, v in batch.items()}
    return batch


class _ResumableSampler(DistributedSampler):
    """DistributedSampler whose epoch order is a function of (seed, epoch) only, able to skip a prefix.

    With ``weights`` (N,) an epoch is N draws with replacement in proportion to them (class-balanced sampling),
    again a function of (seed, epoch) only, sharded over the processes like the plain shuffle."""

    def __init__(self, dataset: Dataset, ctx: DistributedContext, seed: int, weights=None):
        super().__init__(dataset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=seed,
                         drop_last=True)
        self.skip = 0
        self.weights = None
        if weights is not None:
            w = torch.as_tensor(np.asarray(weights, np.float64))
            if w.shape != (len(dataset),) or not torch.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
                raise InputError(f"sample weights must be {len(dataset)} finite non-negative numbers, not all 0")
            self.weights = w

    def __iter__(self) -> Iterator[int]:
        if self.weights is None:
            indices = list(super().__iter__())
        else:
            g = torch.Generator().manual_seed(self.seed + self.epoch)
            drawn = torch.multinomial(self.weights, self.total_size, replacement=True, generator=g).tolist()
            indices = drawn[self.rank: self.total_size: self.num_replicas]
        return iter(indices[self.skip:])


def _batches(loader: DataLoader, sampler: _ResumableSampler, start_step: int) -> Iterator[Any]:
    per_epoch = len(sampler.dataset) // (sampler.num_replicas * loader.batch_size)
    if per_epoch == 0:
        raise InputError(f"the training set has {len(sampler.dataset)} items, fewer than one batch of "
                         f"{loader.batch_size} per process; lower the batch size or add data")
    epoch, offset = divmod(start_step, per_epoch)
    while True:
        sampler.set_epoch(epoch)
        sampler.skip = offset * loader.batch_size
        yield from loader
        epoch, offset = epoch + 1, 0


# ---------------------------------------------------------------------------------------------- loop

def train(*, model: torch.nn.Module, dataset: Dataset,
          step_fn: Callable[[torch.nn.Module, Any, int], StepOutput], config: TrainConfig,
          out: str | os.PathLike, kind: str, model_config: Any,
          validate: Callable[[torch.nn.Module, int], Mapping[str, float]] | None = None,
          select: str | None = None, select_mode: str = "min", collate_fn: Callable | None = None,
          resume: bool = False, extra: Mapping[str, Any] | None = None, progress: bool = True,
          optimizer_factory: Callable[[torch.nn.Module, TrainConfig], torch.optim.Optimizer] | None = None,
          find_unused_parameters: bool = True, plot: bool = True,
          sample_weights: Any = None) -> TrainResult:
    """Train ``model`` on ``dataset`` for ``config.steps`` steps, writing logs and checkpoints under ``out``.

    ``step_fn(model, batch, step)`` gets the (possibly DDP-wrapped) model in train mode and a batch already on
    the device; ``validate(model, step)`` gets the bare model in eval mode under ``torch.no_grad``. ``select``
    names the validation metric that picks ``OUT/best`` (``select_mode`` "min" or "max"). ``extra`` goes into
    every checkpoint's JSON. ``plot`` False skips ``curves.png``. ``sample_weights`` (N,): draw the items in
    proportion to them (with replacement) instead of shuffling. Refuses to overwrite an existing run unless
    ``resume``.
    """
    if select_mode not in ("min", "max"):
        raise InputError(f"select_mode must be 'min' or 'max', got {select_mode!r}")
    out = Path(out)
    ctx = distributed_context()
    last_dir, best_dir = out / "last", out / "best"
    if is_checkpoint(last_dir) and not resume:
        raise InputError(f"{out} already holds a training run; pass --resume to continue it or choose "
                         "another --out folder")
    if resume and not is_checkpoint(last_dir):
        raise InputError(f"nothing to resume: {last_dir} is not a checkpoint (start without --resume)")

    seed_everything(config.seed + ctx.rank)
    model = model.to(ctx.device)
    optimizer = (optimizer_factory(model, config) if optimizer_factory else
                 torch.optim.AdamW(model.parameters(), lr=config.lr, betas=config.betas,
                                   weight_decay=config.weight_decay))
    logs = TrainLogs(out)
    start, best = 0, None
    if resume:
        ck = load_checkpoint(last_dir, kind=kind, map_location=ctx.device)
        model.load_state_dict(ck.state_dict)
        load_optimizer_state(last_dir, optimizer)
        stored = config_from_dict(TrainConfig, ck.extra.get("train_config", {}), strict=False)
        if stored != config:
            log.warning("resuming with a different training config than the run started with")
        if stored.seed != config.seed:
            log.warning("resuming with seed %d although the run started with %d", config.seed, stored.seed)
        start, best = int(ck.extra.get("step", 0)), ck.extra.get("best")
        restore_rng_state({k: v.cpu() for k, v in ck.tensors.items()}, ck.extra.get("rng", {}))
        if ctx.is_main:
            logs.load(start)
        log.info("resumed %s at step %d", out, start)
    elif ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)

    wrapped: torch.nn.Module = model
    if ctx.distributed:
        wrapped = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None,
            find_unused_parameters=find_unused_parameters)
    sampler = _ResumableSampler(dataset, ctx, config.seed, sample_weights)
    loader = DataLoader(dataset, batch_size=config.batch_size, sampler=sampler, drop_last=True,
                        num_workers=config.num_workers, collate_fn=collate_fn,
                        pin_memory=ctx.device.type == "cuda", persistent_workers=False,
                        # its own generator: creating a loader iterator must not consume the global RNG,
                        # or a resumed run would drift from an uninterrupted one
                        generator=torch.Generator().manual_seed(config.seed))
    batches = _batches(loader, sampler, start)

    def checkpoint(folder: Path, step: int, val: Mapping[str, float]) -> None:
        tensors, rng_meta = rng_state()
        info = {"step": step, "best": best, "select": select, "train_config": config_to_dict(config),
                "val_metrics": dict(val), "rng": rng_meta, **dict(extra or {})}
        save_checkpoint(folder, model, model_config, kind, extra=info,
                        optimizer=optimizer if folder == last_dir else None, tensors=tensors)

    def run_validation(step: int) -> dict[str, float]:
        if validate is None:
            return {}
        model.eval()
        try:
            with torch.no_grad():
                return {k: scalar(v) for k, v in validate(model, step).items()}
        finally:
            model.train()

    bar = None
    if progress and ctx.is_main:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=start, desc=f"train {kind}", unit="step", dynamic_ncols=True)
    acc: dict[str, list[float]] = {}
    val_metrics: dict[str, float] = {}
    train_metrics: dict[str, float] = {}
    t0, n_since = time.perf_counter(), 0
    model.train()
    step = start
    for step in range(start, config.steps):
        lr = learning_rate(step, config)
        for group in optimizer.param_groups:
            group["lr"] = lr
        batch = to_device(next(batches), ctx.device)
        result = step_fn(wrapped, batch, step)
        optimizer.zero_grad(set_to_none=True)
        result.loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        acc.setdefault("loss", []).append(scalar(result.loss))
        for k, v in result.metrics.items():
            acc.setdefault(k, []).append(scalar(v))
        n_since += 1
        done = step + 1
        if bar is not None:
            bar.update(1)
        if ctx.is_main and (done % config.log_every == 0 or done == config.steps):
            dt = time.perf_counter() - t0
            train_metrics = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
                             for k, v in acc.items()}
            speed = n_since / max(dt, 1e-9)
            logs.add({"step": done, "lr": lr, "steps_per_s": speed, **train_metrics}, "train")
            if bar is not None:
                bar.set_postfix(loss=f"{train_metrics['loss']:.4f}")
            acc, t0, n_since = {}, time.perf_counter(), 0
            logs.flush(plot=False)
        is_eval = done % config.eval_every == 0 or done == config.steps
        if is_eval and ctx.is_main:
            val_metrics = run_validation(done)
            if val_metrics:
                logs.add({"step": done, **val_metrics}, "val")
                value = val_metrics.get(select) if select else None
                if value is not None and math.isfinite(value) and (
                        best is None or (value < best if select_mode == "min" else value > best)):
                    best = value
                    checkpoint(best_dir, done, val_metrics)
            logs.flush(plot=plot)
        if ctx.is_main and (done % config.checkpoint_every == 0 or done == config.steps):
            checkpoint(last_dir, done, val_metrics)
        if ctx.distributed and (is_eval or done % config.checkpoint_every == 0):
            dist.barrier()
    if bar is not None:
        bar.close()
    if ctx.is_main and start >= config.steps:
        log.info("%s already reached %d steps; nothing to do", out, config.steps)
    return TrainResult(step=max(start, config.steps), train_metrics=train_metrics, val_metrics=val_metrics,
                       best=best, out=out, history=logs.train + logs.val)
