"""Training the text–motion matching evaluator (Guo et al.'s contrastive loss; official code).

:func:`train_evaluator` draws pairs from the train split with the evaluation loader's rules
(:class:`pgr2m.evaluation.matching_samples.MatchingSamples`), encodes each caption with the chosen text front end
(cached), and runs
:func:`pgr2m.training.loop.train` with :func:`evaluator_step`: the matching loss of matched pairs against each text's
motion shifted by a random 1 ≤ s < B in the batch. Validation embeds the val split in shuffled batches of 32 and
logs R-precision, MM-Dist and the loss; ``OUT/best`` keeps the best R-precision top-1.

All three encoders train jointly from scratch with the matching loss alone. Guo et al. first pre-train the
movement encoder as a reconstruction autoencoder and freeze it; that stage is left out (one stage, one loss;
on the Bandai Namco split 200 joint steps already reach a test top-1 of 0.55, bench/bench_evaluator.py has the
speeds).
"""

from __future__ import annotations

import hashlib
import os
import random
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import (
    CHECKPOINT_KIND,
    Evaluator,
    TextMotionEvaluator,
    TokenFeatureText,
    evaluator_config,
    matching_loss,
    with_text_dims,
)
from pgr2m.evaluation.matching_samples import MatchingSamples, embed_pairs
from pgr2m.training.loop import StepOutput, TrainConfig, TrainResult, with_steps

__all__ = ["TRAIN_CONFIGS", "collate_pairs", "evaluator_step", "make_text_front_end", "train_evaluator"]


def _text_id(text: str) -> int:
    return int.from_bytes(hashlib.sha1(text.encode("utf-8")).digest()[:7], "little")


class _TrainingPairs(torch.utils.data.Dataset):
    """dict(motion (T, F) normalised, length, words (L, D_word), text_length, text_id[, pos (L, 15)])."""

    def __init__(self, samples, text, mean: np.ndarray, std: np.ndarray):
        self.samples, self.text = samples, text
        self.mean, self.std = mean, std

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        it = self.samples[i]
        w = self.text([it.text], [it.tokens])
        n = int(w.lengths[0])
        out = {"motion": torch.from_numpy((it.features - self.mean) / self.std), "length": torch.tensor(it.length),
               "words": w.words[0, :n], "text_length": torch.tensor(n), "text_id": torch.tensor(_text_id(it.text))}
        if w.pos is not None:
            out["pos"] = w.pos[0, :n]
        return out


def collate_pairs(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Pad motions and words to the longest of the batch: motion (B, T, F), words (B, L, D_word)."""

    def pad(key: str) -> torch.Tensor:
        t = max(it[key].shape[0] for it in items)
        return torch.stack([nn.functional.pad(it[key], (0, 0, 0, t - it[key].shape[0])) for it in items])

    out = {k: pad(k) for k in ("motion", "words") + (("pos",) if "pos" in items[0] else ())}
    for k in ("length", "text_length", "text_id"):
        out[k] = torch.stack([it[k] for it in items])
    return out


def evaluator_step(model: nn.Module, batch: dict[str, torch.Tensor], step: int) -> StepOutput:
    """One training step: the matching loss with a random shift 1 ≤ s < B for the mismatched pairs."""
    core = model.module if hasattr(model, "module") else model
    text, motion = model(batch["motion"], batch["length"], batch["words"], batch["text_length"], batch.get("pos"))
    shift = int(torch.randint(1, text.shape[0], ()))
    out = matching_loss(text, motion, core.config.margin, shift, batch["text_id"])
    with torch.no_grad():
        dist = (text[:, None] - motion[None]).pow(2).sum(-1)  # (B, B)
        top1 = (dist.argmin(1) == torch.arange(text.shape[0], device=text.device)).float().mean()
    return StepOutput(out.loss, {"positive": out.positive, "negative": out.negative, "batch_top1": top1})


#: paper: Guo et al. train with Adam at 1e-4, batch 32 [belief]; the step count is ours (no epoch schedule
#: here). small: sized for the Bandai Namco train split on a shared 2-core CPU (about an hour). tiny: tests.
TRAIN_CONFIGS: dict[str, TrainConfig] = {
    "paper": TrainConfig(steps=100_000, batch_size=32, lr=1e-4, betas=(0.9, 0.999), weight_decay=0.0,
                         warmup_steps=0, milestones=(), eval_every=2000, log_every=100,
                         checkpoint_every=2000, seed=123),
    "small": TrainConfig(steps=2000, batch_size=32, lr=3e-4, betas=(0.9, 0.999), weight_decay=0.0,
                         warmup_steps=100, milestones=(1600,), gamma=0.3, eval_every=250, log_every=25,
                         checkpoint_every=250, seed=123),
    "tiny": TrainConfig(steps=30, batch_size=4, lr=1e-2, betas=(0.9, 0.999), weight_decay=0.0,
                        warmup_steps=0, milestones=(), eval_every=15, log_every=5, checkpoint_every=15, seed=0),
}


def make_text_front_end(spec: str, config_name: str):
    """Build the evaluator's text front end from its command-line form.

    The forms: ``default`` (MiniLM tokens; ``hashed:16`` for tiny), ``minilm``, ``hashed[:DIM]``, ``clip:PATH``
    or ``glove:PATH`` (GloVe-300 + POS, the reference's inputs).
    """
    from pgr2m.evaluation.glove import GloveText
    from pgr2m.model.text_encoder import TEXT_ENCODER_FORMS, text_encoder_from_spec, text_encoder_spec

    if spec.startswith("glove:"):
        return GloveText(spec[6:])
    try:
        parsed = text_encoder_spec(spec, config_name)
    except InputError as e:
        raise InputError(f"text encoder {spec!r}: expected {TEXT_ENCODER_FORMS} or glove:PATH") from e
    return TokenFeatureText(text_encoder_from_spec(parsed))


def _validator(val: MatchingSamples | None, text, mean: np.ndarray, std: np.ndarray, batch_size: int):
    if val is None or len(val) < 2:
        return None
    from pgr2m.evaluation.protocol import matching_scores

    order = np.random.default_rng(0).permutation(len(val))  # batches mix clips, as the shuffled test loader

    def validate(model: TextMotionEvaluator, step: int) -> dict[str, float]:
        val.reseed(0)  # the same crops and captions at every validation
        items = [val[int(i)] for i in order]
        ev = Evaluator(model, text, mean, std)
        t, m = embed_pairs(ev, items, batch_size)
        model.eval()
        tt, mm = torch.from_numpy(t), torch.from_numpy(m)
        ids = torch.tensor([_text_id(it.text) for it in items])
        loss = matching_loss(tt, mm, model.config.margin, 1, ids)
        bs = min(32, len(items))
        scores = matching_scores(t, m, batch_size=bs, top_k=min(3, bs))
        out = {"val_loss": float(loss.loss), "val_positive": float(loss.positive), "val_mm_dist": scores.mm_dist}
        for k, r in enumerate(scores.r_precision, start=1):
            out[f"val_top{k}"] = r
        return out

    return validate


def train_evaluator(data: str | os.PathLike, out: str | os.PathLike, config: str = "small",
                    text_encoder: str = "default", steps: int | None = None, batch_size: int | None = None,
                    lr: float | None = None, seed: int | None = None, resume: bool = False,
                    progress: bool = True) -> TrainResult:
    """Train the matching evaluator on ``data``'s train split (validation on its val split, if any).

    ``OUT/best`` is selected on the validation R-precision top-1 (batches of 32 shuffled pairs: what the
    evaluator is for; Guo et al. select on the validation loss, logged beside it with MM-Dist). Returns
    :class:`pgr2m.training.loop.TrainResult`."""
    from pgr2m.data.dataset import MotionDataset
    from pgr2m.training.loop import train

    if config not in TRAIN_CONFIGS:
        raise InputError(f"unknown evaluator config {config!r}; expected one of {sorted(TRAIN_CONFIGS)}")
    recipe = with_steps(replace(TRAIN_CONFIGS[config], **{k: v for k, v in (("batch_size", batch_size),
                                                                       ("lr", lr), ("seed", seed)) if v is not None}),
                        steps)
    train_data = MotionDataset(data, "train")
    text = make_text_front_end(text_encoder, config)
    cfg = with_text_dims(replace(evaluator_config(config), feature_dim=train_data.feature_dim), text.dim,
                         text.pos_dim)
    try:
        val_data = MotionDataset(data, "val")
        val = MatchingSamples(val_data, seed=0) if len(val_data) else None
    except InputError:
        val = None
    mean, std = train_data.mean, train_data.std
    pairs = _TrainingPairs(MatchingSamples(train_data, rng=random), text, mean, std)
    torch.manual_seed(recipe.seed)  # the initial weights are a function of the seed too
    model = TextMotionEvaluator(cfg)
    extra = {"text": text.spec, "mean": mean.tolist(), "std": std.tolist(), "config_name": config,
             "data": str(data), "normalisation": train_data.normalisation}
    return train(model=model, dataset=pairs, step_fn=evaluator_step, config=recipe, out=out, kind=CHECKPOINT_KIND,
                 model_config=cfg, validate=_validator(val, text, mean, std, recipe.batch_size),
                 select="val_top1" if val is not None else None, select_mode="max", collate_fn=collate_pairs,
                 resume=resume,
                 extra=extra, progress=progress)
