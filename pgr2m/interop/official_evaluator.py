"""Guo et al.'s released evaluator for users who have it (official code).

Its files are ``finest.tar`` (Comp_v6_KLD005), GloVe and the meta mean / std.

* the GloVe front end lives in :mod:`pgr2m.evaluation.glove` (re-exported here);
* :data:`OFFICIAL_KEYS` / :func:`map_official_state_dict` — the typed key map from the three official state
  dicts onto :class:`pgr2m.evaluation.evaluator.TextMotionEvaluator`;
* :func:`load_official_evaluator` — ``torch.load(weights_only=True)``, sizes from the tensor shapes, motions
  padded to 196 frames and not masked between convolutions, as the reference evaluates.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.evaluation.evaluator import Evaluator, EvaluatorConfig, TextMotionEvaluator
from pgr2m.evaluation.glove import MAX_TEXT_TOKENS, POS_TAGS, VIP_WORDS, GloveText

__all__ = ["POS_TAGS", "VIP_WORDS", "MAX_TEXT_TOKENS", "GloveText", "OfficialKey", "OFFICIAL_KEYS",
           "map_official_state_dict", "find_official", "load_official_evaluator"]


# ----------------------------------------------------------------------------------- official weights

class OfficialKey(NamedTuple):
    """``finest.tar`` holds one state dict per encoder; ``official`` prefix → ours."""

    entry: str  # top-level key of the checkpoint dict
    official: str  # parameter-name prefix inside that state dict
    ours: str  # prefix in :class:`TextMotionEvaluator`


OFFICIAL_KEYS: tuple[OfficialKey, ...] = (
    OfficialKey("movement_encoder", "main.0.", "movement.conv1."),  # Conv1d(259→512, k4, s2, p1)
    OfficialKey("movement_encoder", "main.3.", "movement.conv2."),  # after Dropout (1), LeakyReLU (2)
    OfficialKey("movement_encoder", "out_net.", "movement.out."),
    OfficialKey("motion_encoder", "", "motion."),  # input_emb, gru, output_net.{0,1,3}, hidden: same names
    OfficialKey("text_encoder", "", "text."),  # pos_emb, input_emb, gru, output_net, hidden: same names
)


def map_official_state_dict(blob: Mapping[str, Mapping[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Map the three state dicts of ``finest.tar`` onto one :class:`TextMotionEvaluator` state dict."""
    out: dict[str, torch.Tensor] = {}
    for entry in dict.fromkeys(k.entry for k in OFFICIAL_KEYS):
        if entry not in blob:
            raise InputError(f"official evaluator checkpoint lacks {entry!r} (has {sorted(blob)})")
        rules = [k for k in OFFICIAL_KEYS if k.entry == entry]
        for name, tensor in blob[entry].items():
            rule = next((r for r in rules if name.startswith(r.official)), None)
            if rule is None:
                raise InputError(f"official evaluator: unexpected parameter {entry}.{name}")
            out[rule.ours + name[len(rule.official):]] = tensor
    return out


def _official_config(state: Mapping[str, torch.Tensor], feature_dim: int) -> EvaluatorConfig:
    return EvaluatorConfig(
        feature_dim=feature_dim, contact_dims=feature_dim - int(state["movement.conv1.weight"].shape[1]),
        movement_hidden=int(state["movement.conv1.weight"].shape[0]),
        movement_latent=int(state["movement.conv2.weight"].shape[0]),
        motion_hidden=int(state["motion.hidden"].shape[-1]), text_hidden=int(state["text.hidden"].shape[-1]),
        embed_dim=int(state["text.output_net.3.weight"].shape[0]),
        word_dim=int(state["text.input_emb.weight"].shape[1]),
        pos_dim=int(state["text.pos_emb.weight"].shape[1]) if "text.pos_emb.weight" in state else 0,
        mask_padding=False)


def find_official(p: Path) -> Path | None:
    """Find ``finest.tar`` at ``p`` or in its usual sub-folders; None when there is none."""
    for q in (p, p / "finest.tar", p / "model" / "finest.tar", p / "text_mot_match" / "model" / "finest.tar"):
        if q.is_file():
            return q
    return None


def load_official_evaluator(path: str | os.PathLike, glove: str | os.PathLike, meta: str | os.PathLike,
                            map_location: str = "cpu") -> Evaluator:
    """Guo et al.'s ``finest.tar`` (read with ``torch.load(weights_only=True)``), GloVe, and the meta mean/std.

    Motions are padded to 196 frames and not masked between convolutions, as the reference evaluates."""
    file = find_official(Path(path))
    if file is None:
        raise InputError(f"{path}: no finest.tar (expected text_mot_match/model/finest.tar)")
    try:
        blob = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # a non-weights pickle, or a damaged file
        raise InputError(f"{file}: cannot be read as weights only ({exc})") from exc
    state = map_official_state_dict(blob)
    meta = Path(meta)
    mean = np.load(meta / "mean.npy", allow_pickle=False) if (meta / "mean.npy").is_file() else None
    std = np.load(meta / "std.npy", allow_pickle=False) if (meta / "std.npy").is_file() else None
    if mean is None or std is None:
        raise InputError(f"{meta}: expected mean.npy and std.npy (the evaluator bundle's meta folder)")
    cfg = _official_config(state, int(mean.shape[-1]))
    model = TextMotionEvaluator(cfg)
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise InputError(f"{file}: weights do not fit (missing {missing[:4]}, unexpected {unexpected[:4]})")
    return Evaluator(model.to(map_location), GloveText(glove), mean, std, source=str(file), pad_to=196)
