"""Training the Base and Refine Transformers on a HumanML3D-layout folder.

The library functions are :func:`train_base` and :func:`train_refine`; ``pgr2m train base|refine`` is a thin
CLI over them.

Samples follow the official rules (:class:`pgr2m.data.dataset.TextMotionSamples`: 40 ≤ T < 200 frames, sub-span
captions, crops to a multiple of 4); pose codes are parsed from the clip's joints and taken at frames
s, s+4, … of the crop; the refine targets are the frozen tokenizer's residual indices of that crop (eval mode,
the official default). The generic loop (:func:`pgr2m.training.loop.train`) gives progress, logs, plots,
last/best checkpoints, ``--resume``, ``--seed`` and torchrun. A run records what ``pgr2m generate`` needs:
the tokenizer (and base) run, the text encoder, the feature mean/std.

Kept from the reference: with probability 1/3 one token (and its 4 frames) is dropped at the head or the
tail. Not reproduced: the keyword slots (captions only; the data has no keywords). The corruption schedule
is p = max(0.1, 0.99^step) (the reference's extra 0.99 every 200 iterations is a documented bug).

Ours: ``train base --cond-drop p`` replaces each sample's text prefix by the null condition with probability p
(default 0, as the reference), for classifier-free guidance at sampling (``generate --guidance``). A
:class:`Sampling` (``--long-clips window``, ``--balance ALPHA``) trains on random windows of clips longer than the
samples' maximum instead of dropping them, and draws the samples class-balanced by their captions' action labels
(weight n_action^-ALPHA); both are off by default (the reference's rules). ``--init RUN`` starts a new run from a
trained run's weights with a fresh optimiser and schedule (fine-tuning).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from pgr2m.data.dataset import MotionDataset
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
from pgr2m.model.checkpoint import (
    is_checkpoint,
    load_checkpoint,
    model_from_checkpoint,
    resolve_run,
)
from pgr2m.model.config_json import config_from_dict
from pgr2m.model.refine_transformer import (
    REFINE_CONFIGS,
    RefineTransformer,
    refine_loss,
    sample_training_stages,
)
from pgr2m.model.text_encoder import (
    TextEncoder,
    text_encoder_from_spec,
    text_encoder_spec,
)
from pgr2m.model.tokenizer import Tokenizer
from pgr2m.pipeline.text_to_motion import BASE_KIND, FPS, REFINE_KIND
from pgr2m.training.loop import StepOutput, TrainConfig, TrainResult, train, with_steps
from pgr2m.training.tokenizer import load_tokenizer_run
from pgr2m.training.transformer_samples import Sampling, TransformerSamples, caption_action, collate

__all__ = ["RECIPES", "PKEEP", "MIN_SAMPLING", "make_text_encoder", "base_step", "refine_step", "train_base",
           "train_refine", "recipe_for"]

log = logging.getLogger(__name__)

# optimisation recipes: the paper's values (paper Sec. V-B, experimental setup) for 'paper'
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

PKEEP = 0.5          # corruption keep probability (official code)
MIN_SAMPLING = 0.1   # floor of the clean-input probability (official code, hard-coded in the reference)


def make_text_encoder(spec: str, config_name: str) -> TextEncoder:
    """Build a text encoder from ``minilm`` (default), ``hashed[:DIM]`` or ``clip:PATH``.

    The forms are those of :func:`pgr2m.model.text_encoder.text_encoder_spec`.
    """
    return text_encoder_from_spec(text_encoder_spec(spec, config_name))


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


def refine_step(model, batch, step: int, cond_drop: float = 0.0) -> StepOutput:
    """Run one Refine Transformer training step's forward: the loss on a randomly drawn stage per sample.

    ``cond_drop`` > 0 trains for classifier-free guidance (prefixes → the null condition, as the base)."""
    core = model.module if hasattr(model, "module") else model
    residual, lengths = batch["residual"], batch["length"]
    stage = sample_training_stages(residual.shape[0], core.config.num_stages)
    cond, cond_mask = drop_conditions(batch["cond"], batch["cond_mask"], cond_drop)
    logits = model(cond, cond_mask, batch["pose"], residual, stage, lengths)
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



def recipe_for(kind: str, config: str, **overrides) -> TrainConfig:
    """Return the optimisation recipe of ``kind`` (``base`` / ``refine``) and size ``config``.

    ``overrides`` (steps, batch_size, lr, seed; None = keep) replace fields; a new ``steps`` keeps the
    schedule's shape (:func:`pgr2m.training.loop.with_steps`), as for every pgr2m trainer."""
    if (kind, config) not in RECIPES:
        raise InputError(f"no {kind} recipe {config!r}; expected one of "
                         f"{sorted(c for k, c in RECIPES if k == kind)}")
    steps = overrides.pop("steps", None)
    recipe = dataclasses.replace(RECIPES[(kind, config)], **{k: v for k, v in overrides.items() if v is not None})
    return with_steps(recipe, steps)


def _common(data: str | os.PathLike, tokenizer: str | os.PathLike, out: str | os.PathLike, config: str):
    tok_dir, tok, tok_norm, convention = load_tokenizer_run(tokenizer)
    if not is_checkpoint(tok_dir):
        raise InputError(f"{tokenizer}: an official tokenizer bundle; the Transformers train on a pgr2m "
                         "tokenizer run or checkpoint ('pgr2m train tokenizer')")
    train_data = MotionDataset(data, "train")
    try:
        val_data = MotionDataset(data, "val")
    except InputError:
        val_data = None
    out_dir = Path(out).resolve()
    # paths as the user gave them plus relative ones: no absolute path of the training machine is recorded
    extra = {"data": str(data), "tokenizer": str(tokenizer), "fps": FPS,
             "tokenizer_relative": os.path.relpath(tok_dir.resolve(), out_dir),
             "pose_convention": convention, "config_name": config}
    return tok_dir, tok, tok_norm, convention, train_data, val_data, extra


def _fit(kind: str, model, cfg, encoder: TextEncoder, residual_from: Tokenizer | None, convention: str,
         tok_norm, train_data, val_data, recipe: TrainConfig, out, extra: dict, step_fn, resume: bool,
         progress: bool, sampling: Sampling | None) -> TrainResult:
    def mk(d, s, long_clips, drop_forward=0.0, drop_style=0.0):
        return TransformerSamples(d, encoder, cfg.cond_len, cfg.use_keywords, cfg.max_tokens, residual_from,
                                  convention, s, tok_norm, long_clips=long_clips, drop_forward=drop_forward,
                                  drop_style=drop_style)

    sampling = sampling or Sampling()
    train_set = mk(train_data, recipe.seed, sampling.long_clips, sampling.drop_forward, sampling.drop_style)
    # validation keeps the reference's rule (whole clips of 40–199 frames, captions as written), comparable
    # across samplings
    val_set = mk(val_data, 0, "drop") if val_data is not None and len(val_data) else None
    weights = None
    if sampling.balance > 0:
        weights = train_set.samples.balance_weights(sampling.balance, caption_action)
    windows = sum(e.window for e in train_set.samples.entries)
    log.info("%s: %d training samples (%d of them windows of longer clips)%s", kind, len(train_set), windows,
             f", class-balanced with alpha {sampling.balance}" if weights is not None else "")
    # the caption drops are recorded when used: older runs read the same
    extra.update(sampling={k: v for k, v in dataclasses.asdict(sampling).items()
                           if k not in ("drop_forward", "drop_style") or v})
    return train(model=model, dataset=train_set, step_fn=step_fn,
                 config=recipe, out=out, kind=BASE_KIND if kind == "base" else REFINE_KIND,
                 model_config=cfg, validate=_validator(kind, val_set, recipe.batch_size),
                 select="val_loss" if val_set is not None else None, collate_fn=collate,
                 resume=resume, extra=extra, progress=progress, sample_weights=weights,
                 optimizer_factory=lambda m, c: torch.optim.AdamW(
                     [p for p in m.parameters() if p.requires_grad], lr=c.lr, betas=c.betas,
                     weight_decay=c.weight_decay))


def _init_from(init: str | os.PathLike | None, kind: str, model: torch.nn.Module, cfg, extra: dict,
               out: str | os.PathLike) -> dict | None:
    """Load ``init``'s weights into ``model`` (fine-tuning), checking that its kind and config are ``cfg``.

    Where they came from is recorded in ``extra``. Returns the init checkpoint's extra (None without
    ``init``)."""
    if init is None:
        return None
    folder = resolve_run(init)
    ck = load_checkpoint(folder, kind=BASE_KIND if kind == "base" else REFINE_KIND)
    stored = config_from_dict(type(cfg), ck.config)
    if stored != cfg:
        diff = {k: (v, getattr(cfg, k)) for k, v in dataclasses.asdict(stored).items() if getattr(cfg, k) != v}
        raise InputError(f"{init}: the {kind} Transformer there has another config than this run's "
                         f"(field: (init, this run) {diff}); --init needs the same --config and text encoder")
    model.load_state_dict(ck.state_dict)
    extra.update(init=str(init), init_relative=os.path.relpath(folder.resolve(), Path(out).resolve()),
                 init_step=ck.extra.get("step"))
    log.info("%s: starting from the weights of %s (step %s)", kind, folder, ck.extra.get("step"))
    return ck.extra


def _check_cond_drop(cond_drop: float) -> None:
    """Refuse a condition-dropout probability outside [0, 1) (1 would never show the text)."""
    if not 0.0 <= cond_drop < 1.0:
        raise InputError(f"cond_drop must be in [0, 1); got {cond_drop}")


def train_base(data: str | os.PathLike, tokenizer: str | os.PathLike, out: str | os.PathLike, *,
               config: str = "small", text_encoder: str = "default", cond_drop: float = 0.0,
               steps: int | None = None, batch_size: int | None = None, lr: float | None = None,
               seed: int | None = None, resume: bool = False, progress: bool = True,
               sampling: Sampling | None = None, init: str | os.PathLike | None = None) -> TrainResult:
    """Train the Base Transformer (text → pose codes) on ``data`` with a trained ``tokenizer`` run into ``out``.

    ``text_encoder``: ``minilm`` (``default``; ``hashed:16`` for ``tiny``), ``hashed[:DIM]`` or ``clip:PATH``;
    with ``init`` (a base run or checkpoint to fine-tune) ``default`` means the init's encoder.
    ``cond_drop`` > 0 trains for classifier-free guidance. ``sampling``: see :class:`Sampling` (default: the
    reference's)."""
    _check_cond_drop(cond_drop)
    recipe = recipe_for("base", config, steps=steps, batch_size=batch_size, lr=lr, seed=seed)
    _, _, tok_norm, convention, train_data, val_data, extra = _common(data, tokenizer, out, config)
    if init is not None and text_encoder == "default":
        encoder = text_encoder_from_spec(load_checkpoint(resolve_run(init), kind=BASE_KIND).extra["text_encoder"])
    else:
        encoder = make_text_encoder(text_encoder, config)
    cfg = dataclasses.replace(BASE_CONFIGS[config], cond_dim=encoder.dim)
    model = BaseTransformer(cfg)
    init_extra = _init_from(init, "base", model, cfg, extra, out)
    if init_extra is not None and init_extra.get("text_encoder") != encoder.spec:
        raise InputError(f"{init}: trained with the text encoder {init_extra.get('text_encoder')}, not "
                         f"{encoder.spec}; fine-tune with the same --text-encoder")
    mean, std = tok_norm if tok_norm is not None else (train_data.mean, train_data.std)
    extra.update(text_encoder=encoder.spec, mean=np.asarray(mean).tolist(), std=np.asarray(std).tolist(),
                 cond_drop=float(cond_drop))
    return _fit("base", model, cfg, encoder, None, convention, tok_norm, train_data, val_data, recipe, out, extra,
                functools.partial(base_step, cond_drop=cond_drop), resume, progress, sampling)


def train_refine(data: str | os.PathLike, tokenizer: str | os.PathLike, base: str | os.PathLike,
                 out: str | os.PathLike, *, config: str = "small", steps: int | None = None,
                 batch_size: int | None = None, lr: float | None = None, seed: int | None = None,
                 resume: bool = False, progress: bool = True, sampling: Sampling | None = None,
                 init: str | os.PathLike | None = None, cond_drop: float = 0.0) -> TrainResult:
    """Train the Refine Transformer (pose codes → residual codes) on ``data`` over a trained ``base`` run.

    The refine's pose-code embedding is the base's, frozen — with ``init`` (a refine run or checkpoint to
    fine-tune) the init's own frozen copy, which it was trained with. ``cond_drop`` > 0 trains for
    classifier-free guidance of the residual codes. ``sampling``: see :class:`Sampling` (default: the reference's)."""
    _check_cond_drop(cond_drop)
    recipe = recipe_for("refine", config, steps=steps, batch_size=batch_size, lr=lr, seed=seed)
    tok_dir, tok, tok_norm, convention, train_data, val_data, extra = _common(data, tokenizer, out, config)
    base_dir = resolve_run(base)
    ck = load_checkpoint(base_dir, kind=BASE_KIND)
    base_model = model_from_checkpoint(ck, BaseTransformer, BaseTransformerConfig)
    encoder = text_encoder_from_spec(ck.extra["text_encoder"])
    tc = tok.config
    if tc.num_stages < 1:
        raise InputError(f"{tok_dir}: a CoMo tokenizer has no residual codes to refine")
    bc = base_model.config
    cfg = dataclasses.replace(REFINE_CONFIGS[config], cond_dim=encoder.dim, cond_len=bc.cond_len,
                              use_keywords=bc.use_keywords, width=bc.width, num_stages=tc.num_stages,
                              codebook_size=tc.codebook_size)
    model = RefineTransformer(cfg)
    model.init_pose_embedding(base_model, freeze=True)
    extra.update(base=str(base), base_relative=os.path.relpath(base_dir.resolve(), Path(out).resolve()))
    init_extra = _init_from(init, "refine", model, cfg, extra, out)
    if init_extra is not None and "pose_embedding_from" in init_extra:
        extra["pose_embedding_from"] = init_extra["pose_embedding_from"]
    elif init_extra is not None:
        extra["pose_embedding_from"] = f"the --init run {init} (its own frozen copy)"
    extra["cond_drop"] = float(cond_drop)
    return _fit("refine", model, cfg, encoder, tok, convention, tok_norm, train_data, val_data, recipe, out, extra,
                functools.partial(refine_step, cond_drop=cond_drop), resume, progress, sampling)
