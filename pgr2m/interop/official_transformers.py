"""Official PGR²M Transformer state dicts (official code) → our Base and Refine Transformers.

The official checkpoint's ``'trans'`` entry is a ``BaseTrans`` state dict, its ``'r_trans'`` entry a
``RefineTrans`` one; their parameter names are mapped onto :class:`~pgr2m.model.base_transformer.BaseTransformer`
and :class:`~pgr2m.model.refine_transformer.RefineTransformer`, sizes taken from the tensor shapes (the head
count from the run's ``arguments.yaml``). Tensors only: reading the file is the caller's
(``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import torch

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import BaseTransformer, BaseTransformerConfig
from pgr2m.model.refine_transformer import RefineTransformer, RefineTransformerConfig

__all__ = ["official_base_transformer", "official_refine_transformer"]


def official_base_transformer(state: dict[str, torch.Tensor], heads: int = 16,
                              use_keywords: bool = True) -> BaseTransformer:
    """Build a :class:`BaseTransformer` from the official ``BaseTrans`` state dict (the ``'trans'`` entry).

    ``trans_base.blocks.*`` then ``trans_head.blocks.*`` become ``blocks.0..L−1``; the unused learned position
    table and the attention-mask buffers are ignored; the stored sinusoid ``trans_base.pos_embed.embed``
    (62, 1, D) replaces ours. ``heads`` comes from ``arguments.yaml`` (n_head_gpt); ``use_keywords`` sets the
    prefix length (12, or 1 for KIT †).
    """
    def blocks(prefix: str) -> list[int]:
        return sorted({int(k.split(".")[2]) for k in state if k.startswith(prefix + ".blocks.")})

    try:
        width, cond_dim = state["trans_base.cond_emb.weight"].shape
        order = [("trans_base", i) for i in blocks("trans_base")] + [("trans_head", i) for i in blocks("trans_head")]
        pe = state["trans_base.pos_embed.embed"].reshape(-1, width)
    except KeyError as exc:
        raise InputError(f"not an official base Transformer state dict (missing {exc})") from None
    cond_len = 12 if use_keywords else 1
    cfg = BaseTransformerConfig(width=int(width), layers=len(order), heads=heads, cond_dim=int(cond_dim),
                                cond_len=cond_len, max_tokens=pe.shape[0] - cond_len, use_keywords=use_keywords)
    mine = {"cond_emb.weight": "trans_base.cond_emb.weight", "cond_emb.bias": "trans_base.cond_emb.bias",
            "tok_emb.weight": "trans_base.tok_emb.weight", "tok_emb.bias": "trans_base.tok_emb.bias",
            "ln_f.weight": "trans_head.ln_f.weight", "ln_f.bias": "trans_head.ln_f.bias",
            "head.weight": "trans_head.head.weight"}
    for j, (stack, i) in enumerate(order):
        for part in ("ln1", "ln2", "attn.key", "attn.query", "attn.value", "attn.proj", "mlp.0", "mlp.2"):
            for p in ("weight", "bias"):
                mine[f"blocks.{j}.{part}.{p}"] = f"{stack}.blocks.{i}.{part}.{p}"
    model = BaseTransformer(cfg)
    missing = [v for v in mine.values() if v not in state]
    if missing:
        raise InputError(f"official base state dict lacks {missing[:4]}")
    model.load_state_dict({k: state[v] for k, v in mine.items()})
    model.pos = pe[: model.block_size].float().clone()
    return model.eval()


def official_refine_transformer(state: dict[str, torch.Tensor], heads: int = 8,
                                use_keywords: bool = True) -> RefineTransformer:
    """Build a :class:`RefineTransformer` from the official ``RefineTrans`` state dict (``'r_trans'``).

    Takes ``embed_proj_shared_weight`` (S, K + 2, D) without its 2 spare classes, ``proc_in.{cond_emb,
    pose_tok_emb, quant_emb}`` and ``trans_base.blocks.*``; aliases, duplicates and the ``_`` leftovers are
    ignored (official code). The stored sinusoid ``proc_in.pos_embed.embed`` replaces ours.
    """
    try:
        table = state["embed_proj_shared_weight"]
        width, cond_dim = state["proc_in.cond_emb.weight"].shape
        pe = state["proc_in.pos_embed.embed"].reshape(-1, width)
    except KeyError as exc:
        raise InputError(f"not an official refine Transformer state dict (missing {exc})") from None
    layers = len({int(k.split(".")[2]) for k in state if k.startswith("trans_base.blocks.")})
    s, k2, _ = table.shape
    cfg = RefineTransformerConfig(width=int(width), layers=layers, heads=heads, cond_dim=int(cond_dim),
                                  cond_len=12 if use_keywords else 1, max_tokens=min(50, pe.shape[0]),
                                  num_stages=int(s), codebook_size=int(k2) - 2, use_keywords=use_keywords)
    mine = {"codes": table[:, : k2 - 2]}
    try:
        for name, off in (("cond_emb", "cond_emb"), ("pose_emb", "pose_tok_emb"), ("stage_emb", "quant_emb")):
            for p in ("weight", "bias"):
                mine[f"{name}.{p}"] = state[f"proc_in.{off}.{p}"]
        for i in range(layers):
            for part in ("ln1", "ln2", "attn.key", "attn.query", "attn.value", "attn.proj", "mlp.0", "mlp.2"):
                for p in ("weight", "bias"):
                    mine[f"blocks.{i}.{part}.{p}"] = state[f"trans_base.blocks.{i}.{part}.{p}"]
    except KeyError as exc:
        raise InputError(f"official refine state dict lacks {exc}") from None
    model = RefineTransformer(cfg)
    model.load_state_dict(mine)
    model.pos = pe[: cfg.max_tokens].float().clone()
    return model.eval()
