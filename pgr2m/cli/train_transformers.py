"""The work behind ``pgr2m train base|refine`` (:mod:`pgr2m.cli.cmd_train_transformers` registers the
command and loads this, and with it torch, only when it runs)."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import logging
import os
import random
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from pgr2m.cli.train_args import print_training_result
from pgr2m.data.dataset import MotionDataset, TextMotionSamples
from pgr2m.errors import InputError
from pgr2m.model.base_transformer import (
    BASE_CONFIGS,
    BaseTransformer,
    BaseTransformerConfig,
    base_loss,
    corrupt_rows,
    drop_conditions,
    token_rows,
)
from pgr2m.model.checkpoint import config_from_dict, is_checkpoint, load_checkpoint
from pgr2m.model.refine_transformer import (
    REFINE_CONFIGS,
    RefineTransformer,
    refine_loss,
    sample_training_stages,
)
from pgr2m.model.text_encoder import (
    HashedBagOfWords,
    MiniLMEncoder,
    TextEncoder,
    condition_prefix,
    text_encoder_from_spec,
)
from pgr2m.model.tokenizer import Tokenizer
from pgr2m.pipeline.generate import BASE_KIND, FPS, REFINE_KIND, resolve_run
from pgr2m.posecodes import MODEL_STRIDE, parse
from pgr2m.training.loop import StepOutput, TrainConfig, train
from pgr2m.training.tokenizer import load_tokenizer_run

log = logging.getLogger(__name__)

# optimisation recipes: paper values from architecture.md §4.3 (base) and §5.3 (refine)
RECIPES: dict[tuple[str, str], TrainConfig] = {
    ("base", "paper"): TrainConfig(steps=300_000, batch_size=64, lr=1e-4, betas=(0.5, 0.9), weight_decay=1e-6,
                                   warmup_steps=0, milestones=(150_000,), gamma=0.05, eval_every=10_000,
                                   checkpoint_every=10_000, seed=123),
    ("refine", "paper"): TrainConfig(steps=150_000, batch_size=64, lr=2e-4, betas=(0.5, 0.9),
                                     weight_decay=1e-6, warmup_steps=5000, milestones=(45_000,), gamma=0.5,
                                     eval_every=1000, checkpoint_every=10_000, seed=123),
    # small: the default model's runs (one thread each, base and refine side by side on a 2-core CPU): base
    # 7,000 steps in 91 min (1.3–1.8 steps/s), refine 5,000 steps in 63 min; validation still falling at the end
    ("base", "small"): TrainConfig(steps=7000, batch_size=32, lr=3e-4, betas=(0.9, 0.99), weight_decay=1e-6,
                                   warmup_steps=500, milestones=(6000,), gamma=0.1, eval_every=1000,
                                   checkpoint_every=1000, seed=123),
    ("refine", "small"): TrainConfig(steps=5000, batch_size=32, lr=3e-4, betas=(0.9, 0.99), weight_decay=1e-6,
                                     warmup_steps=500, milestones=(4500,), gamma=0.1, eval_every=1000,
                                     checkpoint_every=1000, seed=123),
    ("base", "tiny"): TrainConfig(steps=20, batch_size=2, lr=3e-3, betas=(0.9, 0.99), weight_decay=0.0,
                                  warmup_steps=0, milestones=(), eval_every=10, log_every=5,
                                  checkpoint_every=10, seed=0),
    ("refine", "tiny"): TrainConfig(steps=20, batch_size=2, lr=3e-3, betas=(0.9, 0.99), weight_decay=0.0,
                                    warmup_steps=0, milestones=(), eval_every=10, log_every=5,
                                    checkpoint_every=10, seed=0),
}

PKEEP = 0.5          # corruption keep probability (§4.3)
MIN_SAMPLING = 0.1   # floor of the clean-input probability (§4.3, hard-coded in the reference)


def make_text_encoder(spec: str, config_name: str) -> TextEncoder:
    """``minilm`` (default), ``hashed[:DIM]`` or ``clip:PATH``."""
    if spec == "default":
        spec = "hashed:16" if config_name == "tiny" else "minilm"
    if spec == "minilm":
        return MiniLMEncoder()
    if spec.startswith("hashed"):
        dim = int(spec.split(":", 1)[1]) if ":" in spec else 64
        return HashedBagOfWords(dim)
    if spec.startswith("clip:"):
        return text_encoder_from_spec({"backend": "clip", "path": spec[5:]})
    raise InputError(f"--text-encoder {spec!r}: expected minilm, hashed[:DIM] or clip:PATH")


class TransformerSamples(Dataset):
    """Items for both Transformers: dict(text vectors/mask (P, D_text), pose (T′, 392), length, residual)."""

    def __init__(self, data: MotionDataset, encoder: TextEncoder, cond_len: int, use_keywords: bool,
                 max_tokens: int, tokenizer: Tokenizer | None, convention: str, seed: int,
                 norm: tuple[np.ndarray, np.ndarray] | None = None):
        max_len = min(200, MODEL_STRIDE * max_tokens + 1)
        self.samples = TextMotionSamples(data, min_len=min(40, max_len - 1), max_len=max_len,
                                         unit=MODEL_STRIDE, seed=seed)
        self.data, self.encoder, self.tokenizer = data, encoder, tokenizer
        self.cond_len, self.use_keywords, self.convention = cond_len, use_keywords, convention
        # the tokenizer's own normalisation for its residual targets (the same stats when trained on this data)
        self._renorm = None
        if norm is not None and not (np.allclose(norm[0], data.mean) and np.allclose(norm[1], data.std)):
            self._renorm = (torch.from_numpy(data.mean), torch.from_numpy(data.std),
                            torch.from_numpy(np.asarray(norm[0], np.float32)),
                            torch.from_numpy(np.asarray(norm[1], np.float32)))
        self._rng = random.Random(seed + 1)
        self._codes: dict[str, np.ndarray] = {}
        self._residual: dict[tuple[str, int, int], torch.Tensor] = {}   # ≤ 12 crops per entry: cache them
        self._text: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        texts = sorted({c.text for e in self.samples.entries for c in e.captions})
        for i in range(0, len(texts), 64):                               # encode every caption once, batched
            chunk = texts[i: i + 64]
            p = condition_prefix(encoder, chunk, cond_len, use_tokens=not use_keywords)
            for k, t in enumerate(chunk):
                self._text[t] = (p.vectors[k], p.mask[k])

    def __len__(self) -> int:
        return len(self.samples)

    def reseed(self, seed: int) -> None:
        """Restart the crop / caption / token-drop draws (validation sees the same items every time)."""
        self.samples.reseed(seed)
        self._rng.seed(seed + 1)

    def codes(self, name: str) -> np.ndarray:
        if name not in self._codes:
            self._codes[name] = parse(self.data.joints(name), self.convention).multihot.numpy()
        return self._codes[name]

    def text(self, text: str) -> tuple[torch.Tensor, torch.Tensor]:
        if text not in self._text:
            p = condition_prefix(self.encoder, [text], self.cond_len, use_tokens=not self.use_keywords)
            self._text[text] = (p.vectors[0], p.mask[0])
        return self._text[text]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        item = self.samples[i]
        pose = torch.from_numpy(self.codes(item.name)[item.start: item.start + item.length: MODEL_STRIDE].copy())
        n = item.length // MODEL_STRIDE
        pose = pose[:n]
        head = 0
        if n > 1 and self._rng.random() < 1 / 3:      # drop one token at the head or the tail (§1.8)
            head = int(self._rng.random() < 0.5)
            pose = pose[1:] if head else pose[:-1]
            n -= 1
        vec, mask = self.text(item.text)
        out = {"cond": vec, "cond_mask": mask, "pose": pose.float(), "length": torch.tensor(n)}
        if self.tokenizer is not None:
            key = (item.name, item.start + head * MODEL_STRIDE, n)
            if key not in self._residual:
                motion = item.motion[head * MODEL_STRIDE: (head + n) * MODEL_STRIDE].float()
                if self._renorm is not None:
                    dm, ds, tm, ts = self._renorm
                    motion = (motion * ds + dm - tm) / ts
                codes = self.tokenizer.encode(motion.unsqueeze(0), pose[None].float())
                self._residual[key] = codes.residual_indices[0].cpu()
            out["residual"] = self._residual[key]
        return out


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    t = max(int(it["length"]) for it in items)
    out = {"cond": torch.stack([it["cond"] for it in items]),
           "cond_mask": torch.stack([it["cond_mask"] for it in items]),
           "length": torch.stack([it["length"] for it in items]),
           "pose": torch.stack([torch.nn.functional.pad(it["pose"], (0, 0, 0, t - it["pose"].shape[0]))
                                for it in items])}
    if "residual" in items[0]:
        out["residual"] = torch.stack([torch.nn.functional.pad(it["residual"], (0, t - it["residual"].shape[1]))
                                       for it in items])
    return out


def base_step(model, batch, step: int, corrupt: bool = True, cond_drop: float = 0.0) -> StepOutput:
    """One base step; ``cond_drop`` > 0 trains for classifier-free guidance (prefixes → the null condition)."""
    lengths = batch["length"]
    target = token_rows(batch["pose"], lengths, rows=int(lengths.max()) + 1)   # (B, T′+1, 394)
    rows = target[:, :-1]
    corrupted = corrupt and bool(torch.rand(()) > max(MIN_SAMPLING, 0.99 ** step))
    if corrupted:
        rows = corrupt_rows(rows, PKEEP)
    cond, cond_mask = drop_conditions(batch["cond"], batch["cond_mask"], cond_drop)
    loss = base_loss(model(cond, cond_mask, rows), target, lengths)
    return StepOutput(loss, {"corrupted": float(corrupted)})


def refine_step(model, batch, step: int) -> StepOutput:
    core = model.module if hasattr(model, "module") else model
    residual, lengths = batch["residual"], batch["length"]
    stage = sample_training_stages(residual.shape[0], core.config.num_stages)
    logits = model(batch["cond"], batch["cond_mask"], batch["pose"], residual, stage, lengths)
    target = residual[torch.arange(residual.shape[0]), stage]
    loss = refine_loss(logits, target, lengths)
    acc = (logits.argmax(-1) == target).float()
    valid = (torch.arange(target.shape[1]).unsqueeze(0) < lengths.view(-1, 1)).float()
    return StepOutput(loss, {"acc": float((acc * valid).sum() / valid.sum())})


def _validator(kind: str, data: Dataset | None, batch_size: int):
    if data is None:
        return None

    def validate(model, step: int) -> dict[str, float]:
        state = torch.random.get_rng_state()
        torch.manual_seed(0)                     # the same validation draws at every evaluation
        data.reseed(0)
        try:
            losses = []
            for start in range(0, min(len(data), 8 * batch_size), batch_size):
                batch = collate([data[i] for i in range(start, min(len(data), start + batch_size))])
                out = base_step(model, batch, 0, corrupt=False) if kind == "base" else refine_step(model, batch, 0)
                losses.append(float(out.loss))
            return {"val_loss": float(np.mean(losses))}
        finally:
            torch.random.set_rng_state(state)
    return validate


def run(args: argparse.Namespace) -> int:
    kind = args.subcommand
    if kind == "refine" and not args.base:
        raise InputError("train refine needs --base RUN (the trained base Transformer)")
    tok_dir, tokenizer, tok_norm, convention = load_tokenizer_run(args.tokenizer)
    if not is_checkpoint(tok_dir):
        raise InputError(f"{args.tokenizer}: an official tokenizer bundle; the Transformers train on a pgr2m "
                         "tokenizer run or checkpoint ('pgr2m train tokenizer')")
    train_data = MotionDataset(args.data, "train")
    try:
        val_data = MotionDataset(args.data, "val")
    except InputError:
        val_data = None
    recipe = RECIPES[(kind, args.config)]
    recipe = dataclasses.replace(recipe, **{k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                                              ("lr", args.lr), ("seed", args.seed))
                                            if v is not None})
    out_dir = Path(args.out).resolve()
    extra = {"data": str(Path(args.data).resolve()), "tokenizer": str(tok_dir.resolve()), "fps": FPS,
             "tokenizer_relative": os.path.relpath(tok_dir.resolve(), out_dir),
             "pose_convention": convention, "config_name": args.config}
    if kind == "base":
        encoder = make_text_encoder(args.text_encoder, args.config)
        cfg = dataclasses.replace(BASE_CONFIGS[args.config], cond_dim=encoder.dim)
        model = BaseTransformer(cfg)
        mean, std = tok_norm if tok_norm is not None else (train_data.mean, train_data.std)
        if not 0.0 <= args.cond_drop < 1.0:
            raise InputError(f"--cond-drop must be in [0, 1); got {args.cond_drop}")
        extra.update(text_encoder=encoder.spec, mean=np.asarray(mean).tolist(), std=np.asarray(std).tolist(),
                     cond_drop=float(args.cond_drop))
        residual_from = None
    else:
        base_dir = resolve_run(args.base)
        ck = load_checkpoint(base_dir, kind=BASE_KIND)
        base = BaseTransformer(config_from_dict(BaseTransformerConfig, ck.config))
        base.load_state_dict(ck.state_dict)
        encoder = text_encoder_from_spec(ck.extra["text_encoder"])
        tc = tokenizer.config
        if tc.num_stages < 1:
            raise InputError(f"{tok_dir}: a CoMo tokenizer has no residual codes to refine")
        cfg = dataclasses.replace(REFINE_CONFIGS[args.config], cond_dim=encoder.dim, cond_len=base.config.cond_len,
                                  use_keywords=base.config.use_keywords, width=base.config.width,
                                  num_stages=tc.num_stages, codebook_size=tc.codebook_size)
        model = RefineTransformer(cfg)
        model.init_pose_embedding(base, freeze=True)
        extra.update(base=str(base_dir.resolve()), base_relative=os.path.relpath(base_dir.resolve(), out_dir))
        residual_from = tokenizer
    mk = lambda d, s: TransformerSamples(d, encoder, cfg.cond_len, cfg.use_keywords, cfg.max_tokens,  # noqa: E731
                                         residual_from, convention, s, tok_norm)
    train_set = mk(train_data, recipe.seed)
    val_set = mk(val_data, 0) if val_data is not None and len(val_data) else None
    step_fn = functools.partial(base_step, cond_drop=args.cond_drop) if kind == "base" else refine_step
    result = train(model=model, dataset=train_set, step_fn=step_fn,
                   config=recipe, out=args.out, kind=BASE_KIND if kind == "base" else REFINE_KIND,
                   model_config=cfg, validate=_validator(kind, val_set, recipe.batch_size),
                   select="val_loss" if val_set is not None else None, collate_fn=collate,
                   resume=args.resume, extra=extra, progress=not args.quiet,
                   optimizer_factory=lambda m, c: torch.optim.AdamW(
                       [p for p in m.parameters() if p.requires_grad], lr=c.lr, betas=c.betas,
                       weight_decay=c.weight_decay))
    print_training_result(f"the {kind} Transformer ({args.config})", result,
                          "lowest val loss" if val_set is not None else "last step")
    return 0
