"""Loading official PGR²M tokenizer checkpoints (``net_best_fid.pth``; official code) and CoMo decoders (official code).

The official file is a torch pickle ``{'net': state_dict, 'nb_iter': int}``; it is read with
``torch.load(weights_only=True)`` (tensors and plain containers only, no code). Parameter names are mapped onto
:class:`pgr2m.model.tokenizer.Tokenizer` by the typed :data:`KEY_RULES` table; the sizes come from the bundle's
``arguments.yaml`` (JSON despite its name) or, without one, from the tensor shapes.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pgr2m.errors import InputError
from pgr2m.model.tokenizer import Tokenizer, TokenizerConfig

__all__ = ["KeyRule", "KEY_RULES", "map_official_state_dict", "official_config", "load_official_tokenizer",
           "OFFICIAL_FILE"]

OFFICIAL_FILE = "net_best_fid.pth"


@dataclass(frozen=True)
class KeyRule:
    """An official parameter-name pattern and how to name it here (``down_t`` = number of CNN stages)."""

    pattern: str
    target: Callable[[re.Match, int], str | None]  # None: the key is recognised and dropped
    note: str


def _stage(m: re.Match, offset: int) -> int:
    return int(m.group(1)) - offset


KEY_RULES: tuple[KeyRule, ...] = (
    KeyRule(r"encoder\.model\.0\.(weight|bias)", lambda m, d: f"encoder.input.{m.group(1)}", "input conv"),
    KeyRule(r"encoder\.model\.(\d+)\.0\.(weight|bias)",
            lambda m, d: f"encoder.down.{_stage(m, 2)}.conv.{m.group(2)}", "strided conv of stage i (2 + i)"),
    KeyRule(r"encoder\.model\.(\d+)\.1\.model\.(\d+)\.(conv1|conv2)\.(weight|bias)",
            lambda m, d: f"encoder.down.{_stage(m, 2)}.res.blocks.{m.group(2)}.{m.group(3)}.{m.group(4)}",
            "residual block j of stage i"),
    KeyRule(r"encoder\.model\.(\d+)\.(weight|bias)",
            lambda m, d: f"encoder.output.{m.group(2)}" if int(m.group(1)) == 2 + d else None, "output conv"),
    KeyRule(r"decoder\.model\.0\.(weight|bias)", lambda m, d: f"decoder.input.{m.group(1)}", "input conv"),
    KeyRule(r"decoder\.model\.(\d+)\.0\.model\.(\d+)\.(conv1|conv2)\.(weight|bias)",
            lambda m, d: f"decoder.up.{_stage(m, 2)}.res.blocks.{m.group(2)}.{m.group(3)}.{m.group(4)}",
            "residual block j of stage i"),
    KeyRule(r"decoder\.model\.(\d+)\.2\.(weight|bias)",
            lambda m, d: f"decoder.up.{_stage(m, 2)}.conv.{m.group(2)}", "conv after the ×2 upsample (index 1)"),
    KeyRule(r"decoder\.model\.(\d+)\.(weight|bias)",
            lambda m, d: {2 + d: "decoder.post", 4 + d: "decoder.output"}.get(int(m.group(1)), "?")
            + f".{m.group(2)}", "post conv (2 + down_t), output conv (4 + down_t)"),
    KeyRule(r"pc_encoder\.codebook\.weight", lambda m, d: "pose_encoder.codebook.weight", "PGR²M pose codebook"),
    KeyRule(r"codebook\.weight", lambda m, d: "pose_encoder.codebook.weight", "CoMo decoder's pose codebook"),
    KeyRule(r"rvq\.layers\.(\d+)\.codebook", lambda m, d: f"rvq.stages.{m.group(1)}.codebook", "R⁽ˢ⁾"),
    KeyRule(r"rvq\.layers\.(\d+)\.attn\.(to_q|to_k|to_v|norm_q|norm_k)\.(weight|bias)",
            lambda m, d: f"rvq.stages.{m.group(1)}.{m.group(2)}.{m.group(3)}", "attention projections / norms"),
)


def map_official_state_dict(state: Mapping[str, torch.Tensor], down_t: int = 2) -> dict[str, torch.Tensor]:
    """Official tokenizer (or CoMo decoder) names → :class:`Tokenizer` names. Unknown keys raise InputError."""
    out: dict[str, torch.Tensor] = {}
    unknown = []
    for key, value in state.items():
        for rule in KEY_RULES:
            m = re.fullmatch(rule.pattern, key)
            if m:
                target = rule.target(m, down_t)
                if target is not None and "?" in target:
                    unknown.append(key)
                elif target is not None:
                    out[target] = value
                break
        else:
            unknown.append(key)
    if unknown:
        raise InputError(f"{len(unknown)} checkpoint keys are not in the official tokenizer layout, e.g. "
                         f"{unknown[:4]}")
    return out


_YAML_FIELDS = {  # arguments.yaml dest → TokenizerConfig field (official code)
    "code_dim": "width", "nb_code": "num_pose_codes", "down_t": "down_t", "depth": "depth",
    "dilation_growth_rate": "dilation_growth", "rvq_num_quantizers": "num_stages", "rvq_nb_code": "codebook_size",
    "rvq_vq_loss_beta": "beta", "params_soft_ent_loss": "entropy_weight", "rvq_loss_weight": "rvq_weight",
    "pdrop_res": "residual_dropout", "rvq_quantize_dropout_prob": "quantize_dropout_prob",
    "rvq_quantize_dropout_cutoff_index": "quantize_dropout_cutoff", "detach_p_latent": "detach_pose_latent",
}


def official_config(state: Mapping[str, torch.Tensor], arguments: Mapping[str, Any] | None = None) -> TokenizerConfig:
    """Sizes from ``arguments.yaml`` where present, checked against (else taken from) the tensor shapes."""
    kw: dict[str, Any] = {}
    if arguments:
        # older parsers wrote rvq_resi_beta (official code); 𝐅 = ẑ + ratio·R̂ is implemented for ratio 1 only
        ratio = arguments.get("rvq_residual_ratio", arguments.get("rvq_resi_beta", 1.0))
        if ratio is not None and float(ratio) != 1.0:
            raise InputError(f"arguments.yaml has residual ratio {ratio}; only 1.0 (the release) is supported")
    for src, dst in _YAML_FIELDS.items():
        if arguments and src in arguments and arguments[src] is not None:
            kw[dst] = type(getattr(TokenizerConfig, dst))(arguments[src])
    book = state.get("pc_encoder.codebook.weight", state.get("codebook.weight"))
    out_w = state.get("decoder.model.6.weight")
    if book is None or out_w is None:
        raise InputError("not a PGR²M tokenizer / CoMo decoder state dict (no pose codebook or decoder output)")
    kw["num_pose_codes"], kw["width"] = int(book.shape[0]), int(book.shape[1])
    kw["feature_dim"] = int(out_w.shape[0])
    stages = sorted({int(k.split(".")[2]) for k in state if k.startswith("rvq.layers.")})
    kw["num_stages"] = len(stages)
    kw["backend"] = "pgr2m" if stages else "como"
    if stages:
        kw["codebook_size"] = int(state["rvq.layers.0.codebook"].shape[0])
    blocks = {int(k.split(".")[5]) for k in state if re.match(r"decoder\.model\.2\.0\.model\.\d+\.", k)}
    kw["depth"] = len(blocks) or kw.get("depth", 3)
    try:
        return TokenizerConfig(**kw)
    except TypeError as exc:
        raise InputError(f"official arguments do not give a tokenizer config: {exc}") from exc


def _read_arguments(folder: Path) -> dict[str, Any] | None:
    path = folder / "arguments.yaml"
    if not path.is_file():
        return None
    text = path.read_text(encoding="utf-8")
    try:
        return json.loads(text)  # the official writer uses json.dump
    except json.JSONDecodeError:
        pass
    try:
        import yaml  # optional: a hand-edited YAML file
    except ImportError as exc:
        raise InputError(f"{path} is not JSON and PyYAML is not installed to read it as YAML") from exc
    return yaml.safe_load(text)


def load_official_tokenizer(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Tokenizer:
    """Load a bundle folder (``net_best_fid.pth`` [+ ``arguments.yaml``]) or a ``.pth`` file as a Tokenizer (eval)."""
    path = Path(path)
    file = path / OFFICIAL_FILE if path.is_dir() else path
    if not file.is_file():
        raise InputError(f"{path}: no {OFFICIAL_FILE} (expected an official PGR²M tokenizer bundle)")
    try:
        blob = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # unpickling refused or a corrupt file
        raise InputError(f"{file}: cannot be read safely as a weights-only checkpoint ({exc})") from exc
    state = blob.get("net", blob) if isinstance(blob, dict) else None
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError(f"{file}: expected a dict with a 'net' state dict of tensors")
    cfg = official_config(state, _read_arguments(file.parent))
    model = Tokenizer(cfg)
    mapped = map_official_state_dict(state, cfg.down_t)
    for s in range(cfg.num_stages):
        mapped[f"rvq.stages.{s}.initialized"] = torch.tensor(True)  # trained codebooks
    missing, unexpected = model.load_state_dict(mapped, strict=False)
    if missing or unexpected:
        raise InputError(f"{file}: official weights do not fill the model (missing {missing[:4]}, unexpected "
                         f"{unexpected[:4]})")
    return model.to(map_location).eval()
