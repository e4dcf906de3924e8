"""Training and evaluating the tokenizer on a HumanML3D-layout dataset (paper Sec. IV-B; official code).

* :data:`TRAIN_CONFIGS` — optimisation presets matching the model configs ``paper``, ``small``, ``tiny``;
* :func:`train_tokenizer` — 64-frame windows with their pose codes at frames s, s+4, …, the generic loop of
  :mod:`pgr2m.training.loop`, validation MPJPE (pose only and with all residual stages) every ``eval_every`` steps,
  ``OUT/best`` selected on the full-stage validation MPJPE (the official run selects on FID, which needs the
  T2M evaluator this project does not have);
* :func:`evaluate_tokenizer` — whole clips (cropped to a multiple of 4 frames), decoded with 0…S stages:
  MPJPE (mm) on recovered joints, per-stage perplexity (whole set and per clip), pose-codebook orthogonality;
* :func:`load_tokenizer_run` — a trained tokenizer with what its users must match: the feature normalisation
  and the pose-code convention it was trained with.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.metrics import (
    MPJPEMeter,
    PerplexityMeter,
    PerplexityResult,
    PoseOrthogonality,
    pose_codebook_orthogonality,
)
from pgr2m.model.checkpoint import load_checkpoint
from pgr2m.model.tokenizer import CHECKPOINT_KIND, Tokenizer, TokenizerConfig, tokenizer_config
from pgr2m.training.loop import StepOutput, TrainConfig, TrainResult, train, with_steps

__all__ = ["TRAIN_CONFIGS", "WINDOW", "pose_code_parser", "tokenizer_step", "TokenizerEval",
           "evaluate_tokenizer", "train_tokenizer", "format_eval_table", "TokenizerRun", "load_tokenizer_run"]

log = logging.getLogger(__name__)

WINDOW = 64  # training window in frames (paper Sec. IV-B: 64 frames, downsampled ×4 → 16 tokens)

#: optimisation presets. ``paper``: the released recipe (official code). ``small``: sized by
#: bench/bench_tokenizer.py to about an hour on a 2-core CPU (PGR²M 1.3 steps/s on one busy core → 4,000
#: steps ≈ 51 min; CoMo 2.8 steps/s); its LR 2e-4 and earlier decay suit the 75× shorter schedule.
#: ``tiny``: tests.
TRAIN_CONFIGS: dict[str, TrainConfig] = {
    "paper": TrainConfig(),
    "small": TrainConfig(steps=4000, batch_size=64, lr=2e-4, warmup_steps=200, milestones=(3200,), gamma=0.1,
                         eval_every=500, log_every=25, checkpoint_every=500),
    "tiny": TrainConfig(steps=20, batch_size=8, lr=1e-3, warmup_steps=2, milestones=(), eval_every=10,
                        log_every=5, checkpoint_every=10),
}
#: validation clips per periodic evaluation (the final ``pgr2m eval tokenizer`` uses all)
VAL_CLIPS = {"paper": 256, "small": 64, "tiny": 4}


def pose_code_parser(convention: str = "body") -> Callable[[np.ndarray], np.ndarray]:
    """joints (T, 22, 3) → per-frame multi-hot (T, 392) float32, via :func:`pgr2m.posecodes.parse`."""
    from pgr2m.posecodes import parse

    def codes(joints: np.ndarray) -> np.ndarray:
        return parse(joints, convention=convention).multihot.numpy().astype(np.float32)

    return codes


def tokenizer_step(model: torch.nn.Module, batch, step: int) -> StepOutput:
    """One training step's forward: batch = (motion (B, 64, F), pose (B, 16, P))."""
    motion, pose = batch
    out = model(motion, pose)
    metrics = {"recon_loss": out.recon_loss, "rvq_loss": out.rvq_loss, "entropy_loss": out.entropy_loss,
               "residual_dropped": float(out.residual_dropped)}
    if out.perplexity.numel() and bool(torch.isfinite(out.perplexity).any()):
        metrics["perplexity"] = float(out.perplexity.nanmean())
    return StepOutput(out.loss, metrics)


# ------------------------------------------------------------------------------------------- evaluation

@dataclass(frozen=True)
class TokenizerEval:
    """A tokenizer evaluation: MPJPE per stage count, the reconstruction loss, perplexity, orthogonality.

    ``mpjpe_mm[s]``: MPJPE decoding with the first s residual stages (s = 0 … S; s = 0 is pose codes only);
    ``root_path_mm[s]`` the same decodes' mean horizontal distance between the reconstructed and the real root
    (both paths start where the clip starts; root-aligned MPJPE cannot see where the body travels);
    ``recon_loss`` the training reconstruction loss with all stages; ``perplexity`` None for CoMo."""

    backend: str
    num_stages: int
    clips: int
    frames: int
    mpjpe_mm: tuple[float, ...]
    recon_loss: float
    perplexity: PerplexityResult | None
    orthogonality: PoseOrthogonality
    root_path_mm: tuple[float, ...] = ()

    @property
    def mpjpe_full(self) -> float:
        """MPJPE (mm) decoding with all S stages."""
        return self.mpjpe_mm[-1]

    def as_dict(self) -> dict:
        """Return the evaluation as the JSON ``pgr2m eval tokenizer --json`` writes."""
        d = {"backend": self.backend, "num_stages": self.num_stages, "clips": self.clips, "frames": self.frames,
             "mpjpe_mm": list(self.mpjpe_mm), "root_path_mm": list(self.root_path_mm),
             "recon_loss": self.recon_loss,
             "orthogonality_categories": self.orthogonality.categories,
             "orthogonality_codes": self.orthogonality.codes}
        if self.perplexity is not None:
            d.update(perplexity_whole_set=self.perplexity.mean_whole_set,
                     perplexity_per_clip=self.perplexity.mean_per_batch,
                     perplexity_stages_whole_set=self.perplexity.whole_set.tolist(),
                     perplexity_stages_per_clip=self.perplexity.per_batch.tolist())
        return d


@torch.no_grad()
def evaluate_tokenizer(model: Tokenizer, dataset, pose_codes: Callable[[np.ndarray], np.ndarray],
                       max_clips: int | None = None, all_stages: bool = True,
                       cache: dict | None = None,
                       normalisation: tuple[np.ndarray, np.ndarray] | None = None) -> TokenizerEval:
    """Reconstruct every clip of ``dataset`` (a :class:`pgr2m.data.dataset.MotionDataset`) with GT pose codes.

    ``all_stages`` False decodes only with 0 and S stages (faster, for periodic validation). ``cache`` (a dict
    kept by the caller) memoises the parsed pose codes across calls. ``normalisation`` (mean, std) is the one the
    tokenizer was trained with (:attr:`TokenizerRun.normalisation`); default: the dataset's.
    """
    from pgr2m.data.features import features_to_joints_torch

    was_training = model.training
    model.eval()
    cfg = model.config
    device = model.device
    f = cfg.factor
    mean, std = (torch.as_tensor(a, dtype=torch.float32, device=device)
                 for a in (normalisation or (dataset.mean, dataset.std)))
    stages = list(range(cfg.num_stages + 1)) if all_stages else sorted({0, cfg.num_stages})
    meters = {s: MPJPEMeter() for s in stages}
    root_err = dict.fromkeys(stages, 0.0)  # Σ over frames of the horizontal root distance (m)
    ppl = PerplexityMeter(cfg.num_stages, cfg.codebook_size) if cfg.num_stages else None
    names = [n for n in dataset.names if dataset.features(n).shape[0] >= f]
    if max_clips is not None and len(names) > max_clips:
        names = names[:: len(names) // max_clips][:max_clips]  # evenly spaced over the split, deterministic
    if not names:
        raise InputError(f"{dataset.root} ({dataset.split}): no clip with at least {f} frames to evaluate")
    cache = {} if cache is None else cache
    losses, frames = [], 0
    try:
        for name in names:
            feats = dataset.features(name)
            length = feats.shape[0] // f * f
            if name not in cache:
                cache[name] = torch.from_numpy(pose_codes(dataset.joints(name)))
            codes = cache[name][:length:f].to(device)[None]  # (1, T′, P): frames 0, 4, 8, …
            raw = torch.from_numpy(feats[:length]).to(device)[None]  # (1, T, F) un-normalised
            motion = (raw - mean) / std
            tok = model.encode(motion, codes)
            latents = torch.cat([model.latent(codes, tok.residual_indices, s) for s in stages])  # (len(s), T′, D)
            recon = model.decoder(latents)  # (len(stages), T, F) normalised
            losses.append(float(model.reconstruction_loss(recon[-1:], motion)))
            gt = features_to_joints_torch(raw.double(), cfg.num_joints)
            pred = features_to_joints_torch((recon * std + mean).double(), cfg.num_joints)
            for k, s in enumerate(stages):
                meters[s].update(pred[k : k + 1], gt)
                root_err[s] += float((pred[k, :, 0, [0, 2]] - gt[0, :, 0, [0, 2]]).norm(dim=-1).sum())  # (T,)
            if ppl is not None:
                ppl.update(tok.residual_indices)
            frames += length
    finally:
        model.train(was_training)
    return TokenizerEval(cfg.backend, cfg.num_stages, len(names), frames,
                         tuple(meters[s].value for s in stages), float(np.mean(losses)),
                         ppl.result() if ppl is not None else None,
                         pose_codebook_orthogonality(model.pose_encoder.codebook.weight),
                         tuple(root_err[s] / frames * 1000.0 for s in stages))


def format_eval_table(results: Sequence[tuple[str, TokenizerEval]]) -> str:
    """Format a plain-text table: one row per (model, stages) with MPJPE, then perplexity and orthogonality."""
    lines = [f"{'model':<24} {'stages':>6} {'MPJPE mm':>9} {'root mm':>8} {'ppl(set)':>9} {'ppl(clip)':>9} "
             f"{'orth70':>8} {'orth392':>8}"]
    for name, ev in results:
        for s, err in enumerate(ev.mpjpe_mm):
            stages = s if len(ev.mpjpe_mm) == ev.num_stages + 1 else (0 if s == 0 else ev.num_stages)
            last = s == len(ev.mpjpe_mm) - 1
            p_set = f"{ev.perplexity.mean_whole_set:9.1f}" if (ev.perplexity and last) else f"{'':>9}"
            p_clip = f"{ev.perplexity.mean_per_batch:9.1f}" if (ev.perplexity and last) else f"{'':>9}"
            orth = (f"{ev.orthogonality.categories:8.4f} {ev.orthogonality.codes:8.4f}" if last
                    else f"{'':>8} {'':>8}")
            label = name if s == 0 else ""
            root = f"{ev.root_path_mm[s]:8.1f}" if len(ev.root_path_mm) > s else f"{'':>8}"
            lines.append(f"{label:<24} {stages:>6} {err:9.1f} {root} {p_set} {p_clip} {orth}")
        if ev.perplexity is not None:
            per = " ".join(f"{v:.1f}" for v in ev.perplexity.whole_set.tolist())
            lines.append(f"{'':<24} per-stage perplexity (whole set): {per}")
    lines.append(f"clips: {results[0][1].clips}, frames: {results[0][1].frames}" if results else "no results")
    return "\n".join(lines)


# -------------------------------------------------------------------------------------------- training

class TokenizerRun(NamedTuple):
    """A trained tokenizer and the conventions it was trained with (from :func:`load_tokenizer_run`)."""

    folder: Path                                              # the checkpoint folder (or official bundle)
    tokenizer: Tokenizer                                      # in eval mode
    normalisation: tuple[np.ndarray, np.ndarray] | None       # feature mean, std (F,) each; None: not recorded
    pose_convention: str                                      # pose parser: "body" (ours) or "official"


def load_tokenizer_run(run: str | os.PathLike, map_location: str | torch.device = "cpu") -> TokenizerRun:
    """Read a run folder (its ``best``, else ``last``), a checkpoint folder or an official bundle, once.

    An official bundle records no normalisation (its users bring the dataset's) and uses the ``official``
    pose-code convention; a pgr2m checkpoint records both (``body`` if older runs did not say).
    """
    from pgr2m.interop.loading import is_official_tokenizer, load_tokenizer, resolve_tokenizer_run

    folder = resolve_tokenizer_run(run)
    if is_official_tokenizer(folder):
        return TokenizerRun(folder, load_tokenizer(folder, map_location), None, "official")
    ck = load_checkpoint(folder, kind=CHECKPOINT_KIND, map_location=map_location)
    norm = None
    if "feature_mean" in ck.extra and "feature_std" in ck.extra:
        norm = (np.asarray(ck.extra["feature_mean"], np.float32), np.asarray(ck.extra["feature_std"], np.float32))
    return TokenizerRun(folder, Tokenizer.from_loaded(ck, map_location), norm,
                        str(ck.extra.get("pose_convention", "body")))


#: the loss weights and how the ends are decoded: an ``init`` run may differ from the new run in these alone
LOSS_FIELDS = ("beta", "entropy_weight", "rvq_weight", "residual_dropout", "quantize_dropout_prob",
               "quantize_dropout_cutoff", "recon_loss", "ric_weight", "root_weight", "edge_tokens")


def _init_tokenizer(init: str | os.PathLike, model: Tokenizer, extra: dict) -> None:
    """Load ``init``'s weights into ``model`` (fine-tuning); the architectures must be the same."""
    from pgr2m.model.checkpoint import resolve_run
    from pgr2m.model.config_json import config_from_dict

    folder = resolve_run(init)
    ck = load_checkpoint(folder, kind=CHECKPOINT_KIND)
    stored = config_from_dict(TokenizerConfig, ck.config)
    cfg = model.config
    diff = {k: (getattr(stored, k), getattr(cfg, k)) for k in stored.__dataclass_fields__
            if k not in LOSS_FIELDS and getattr(stored, k) != getattr(cfg, k)}
    if diff:
        raise InputError(f"{init}: the tokenizer there has another architecture than this run's "
                         f"(field: (init, this run) {diff}); --init needs the same --config and --backend")
    model.load_state_dict(ck.state_dict)
    extra.update(init=str(init), init_step=ck.extra.get("step"))
    log.info("tokenizer: starting from the weights of %s (step %s)", folder, ck.extra.get("step"))


def window_balance_weights(windows, alpha: float) -> np.ndarray:
    """Return sampling weights (N,) for tokenizer windows: a clip weighs n^-alpha, n the clips of its action.

    A clip's action is its captions' one action label (:func:`pgr2m.training.transformer_samples.caption_action`);
    clips with none or several form one class. Normalised to sum to N; alpha 0 gives uniform weights."""
    from pgr2m.data.dataset import class_balance_weights
    from pgr2m.training.transformer_samples import caption_action

    return class_balance_weights([windows.ds.captions(n) for n in windows.names], alpha, caption_action)


def train_tokenizer(data: str | os.PathLike, out: str | os.PathLike, config: str = "small",
                    backend: str = "pgr2m", steps: int | None = None, seed: int | None = None,
                    resume: bool = False, batch_size: int | None = None, eval_every: int | None = None,
                    progress: bool = True, model_config: TokenizerConfig | None = None,
                    train_config: TrainConfig | None = None, lr: float | None = None,
                    root_weight: float | None = None, init: str | os.PathLike | None = None,
                    balance: float = 0.0, edge_tokens: int | None = None,
                    decoder_only: bool = False) -> TrainResult:
    """Train a ``backend`` tokenizer of the named ``config`` on ``data``'s train split; validate on val.

    ``root_weight`` and ``edge_tokens`` override the config's (see :class:`TokenizerConfig`); ``init`` starts
    from a trained tokenizer's weights (same architecture; fine-tuning, a fresh optimiser and schedule);
    ``decoder_only`` (with ``init``) trains the decoder alone (:meth:`Tokenizer.freeze_codes`: every motion
    keeps its codes); ``balance`` α in [0, 1] draws the windows class-balanced by their clips' action (weight
    n^-α; 0: uniform, the reference)."""
    from pgr2m.data.dataset import MotionDataset, TokenizerWindows

    if config not in TRAIN_CONFIGS:
        raise InputError(f"tokenizer config {config!r} is unknown; expected one of {sorted(TRAIN_CONFIGS)}")
    mcfg = model_config or tokenizer_config(config, backend)
    if root_weight is not None:
        mcfg = replace(mcfg, root_weight=root_weight)
    if edge_tokens is not None:
        mcfg = replace(mcfg, edge_tokens=edge_tokens)
    if decoder_only and init is None and not resume:
        raise InputError("--decoder-only trains a trained tokenizer's decoder: give --init")
    tcfg = train_config or TRAIN_CONFIGS[config]
    changes = {k: v for k, v in (("seed", seed), ("batch_size", batch_size),
                                 ("eval_every", eval_every), ("lr", lr)) if v is not None}
    tcfg = replace(tcfg, **changes)
    if train_config is None:
        tcfg = with_steps(tcfg, steps)  # the schedule keeps its shape, as for every trainer
    elif steps is not None:
        tcfg = replace(tcfg, steps=steps)  # an explicit train_config is taken as given
    train_set = MotionDataset(data, "train", feature_dim=mcfg.feature_dim)
    val_set = MotionDataset(data, "val", feature_dim=mcfg.feature_dim)
    parser = pose_code_parser()
    windows = TokenizerWindows(train_set, pose_codes=parser, window=WINDOW, unit=mcfg.factor, seed=None)
    weights = window_balance_weights(windows, balance) if balance > 0 else None
    torch.manual_seed(tcfg.seed)
    model = Tokenizer(mcfg)
    val_cache: dict = {}
    val_clips = VAL_CLIPS[config]

    def validate(m: Tokenizer, step: int) -> dict[str, float]:
        ev = evaluate_tokenizer(m, val_set, parser, max_clips=val_clips, all_stages=False, cache=val_cache)
        res = {"val_recon_loss": ev.recon_loss, "val_mpjpe_mm": ev.mpjpe_full, "val_mpjpe_pose_only_mm":
               ev.mpjpe_mm[0], "val_orthogonality": ev.orthogonality.categories}
        if ev.perplexity is not None:
            res["val_perplexity"] = ev.perplexity.mean_whole_set
        return res

    extra = {"backend": backend, "config_name": config, "data": str(data),
             "normalisation": train_set.normalisation, "feature_mean": train_set.mean.tolist(),
             "feature_std": train_set.std.tolist(), "pose_convention": "body", "window": WINDOW,
             "train_clips": len(windows), "val_clips": len(val_set), "balance": balance}
    if init is not None and not resume:
        _init_tokenizer(init, model, extra)
    if decoder_only:
        model.freeze_codes()
        extra["decoder_only"] = True
    log.info("training a %s %s tokenizer (%d parameters) on %d windows", config, backend,
             model.num_parameters(), len(windows))
    return train(model=model, dataset=windows, step_fn=tokenizer_step, config=tcfg, out=out,
                 kind=CHECKPOINT_KIND, model_config=mcfg, validate=validate, select="val_mpjpe_mm",
                 resume=resume, extra=extra, progress=progress, sample_weights=weights)
