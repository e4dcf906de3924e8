"""The Refine Transformer (paper Sec. III-G, eq. 10–11; official code): residual codes, stage by stage.

Encoder-only, bidirectional over ``[L_c text tokens | 1 stage token | T′ motion tokens]`` with a padding mask:

* text tokens: ``cond_emb`` Linear(D_text → D) of the same prefix the base model reads;
* stage token: ``stage_emb`` Linear(S → D) of the one-hot target stage s (0-based);
* motion token i: ``pose_emb`` Linear(394 → D) of the pose multi-hot (END/PAD bits zero)
  + Σ_{j<s} E_j[c_j,i] (the earlier stages' residual-code embeddings)
  + a fixed sinusoid PE[i] (motion tokens only, as the reference);
* ``codes`` (S, K, D): stage j's table E_j, N(0, 0.02), **tied**: it embeds stage-j codes at the input and
  scores them at the output, logits(s, i) = h_i · E_sᵀ (K classes, no bias). No final LayerNorm.

Training (official code): ground-truth pose and residual codes (teacher forcing), one stage per sample drawn as
s = round((S − 1)(1 − cos(πu/2))), u ~ U(0, 1) (:func:`sample_training_stages`); cross-entropy over the valid
motion positions. Inference (official code): stages 0..S−1 in turn, each predicting all positions in parallel from the
pose codes, the text and the stages chosen so far. ``keep``/``keep_mask`` pin chosen positions to given codes
(editing: residual codes outside the edited span stay bit-identical, the others are re-predicted).

Classifier-free guidance (ours; the reference has none): a refine trained with condition dropout (``pgr2m
train refine --cond-drop p``, the prefix replaced by the base's null condition with probability p) can predict
with ``guidance`` g ≠ 1, each stage's logits u + g · (c − u) from the text's and the null condition's passes.

Deviation: the reference's two spare classes per stage (514 = 512 + 2) are dropped; tables have K rows.
Shapes: B batch, L_c prefix rows, T′ (Tl) motion tokens, S stages, K codes per stage, D width.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from pgr2m.errors import InputError
from pgr2m.model.base_transformer import TOKEN_DIM, BaseTransformer, gumbel_noise, null_condition
from pgr2m.model.blocks import Block, check_transformer_sizes, dense_linear, init_gpt_weights, sinusoid_table
from pgr2m.posecodes import NUM_CODES

__all__ = [
    "RefineTransformerConfig", "REFINE_CONFIGS", "RefineTransformer", "refine_loss", "sample_training_stages",
    "stage_probabilities",
]


@dataclass(frozen=True)
class RefineTransformerConfig:
    """Sizes of the Refine Transformer (defaults: the paper's, official code)."""

    width: int = 1024          # embed_dim_gpt 1024 (official code)
    layers: int = 6            # num_layers 6 (official code)
    heads: int = 8             # n_head_gpt 8, 128 per head (official code)
    mlp_ratio: int = 4         # ff_rate 4 (official code)
    dropout: float = 0.2       # drop_out_rate 0.2 (official code)
    cond_dim: int = 512        # clip_dim 512 (official code); set from the text encoder
    cond_len: int = 12         # sentence + 11 keywords (official code)
    max_tokens: int = 50       # 12 + 1 + 50 = 63 tokens at inference (official code)
    num_stages: int = 6        # S: rvq_num_quantizers 6 (official code); set from the tokenizer
    codebook_size: int = 512   # K: rvq_nb_code 512 (official code); set from the tokenizer
    use_keywords: bool = False  # prefix = sentence + keywords (the paper) or sentence + text tokens (ours)

    def __post_init__(self) -> None:
        check_transformer_sizes(self)


REFINE_CONFIGS: dict[str, RefineTransformerConfig] = {
    "paper": RefineTransformerConfig(),
    "small": RefineTransformerConfig(width=256, layers=3, heads=4, dropout=0.1, cond_dim=384, cond_len=16),
    "tiny": RefineTransformerConfig(width=32, layers=2, heads=2, dropout=0.0, cond_dim=16, cond_len=4,
                                    max_tokens=12, num_stages=2, codebook_size=16),
}


def stage_probabilities(num_stages: int) -> torch.Tensor:
    """Closed-form P(s) of s = round((S − 1)(1 − cos(πu/2))).

    S = 6 gives 0.287, 0.219, 0.160, 0.139, 0.130, 0.064 (official code).
    """
    s1 = num_stages - 1
    if s1 == 0:
        return torch.ones(1, dtype=torch.float64)
    edges = [0.0] + [min(1.0, (k + 0.5) / s1) for k in range(s1)] + [1.0]     # on (1 − cos(πu/2))
    u = [2.0 / math.pi * math.acos(1.0 - e) for e in edges]                   # invert to u
    return torch.tensor([u[k + 1] - u[k] for k in range(num_stages)], dtype=torch.float64)


def sample_training_stages(batch: int, num_stages: int,
                           generator: torch.Generator | None = None) -> torch.Tensor:
    """One target stage per sample, s = round((S − 1)(1 − cos(πu/2))), u ~ U(0, 1) (official code) → (B,) int64."""
    u = torch.rand(batch, generator=generator, dtype=torch.float64)
    return torch.round((num_stages - 1) * (1.0 - torch.cos(math.pi * u / 2))).long()


def refine_loss(logits: torch.Tensor, target: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over valid motion positions (mean over the batch's valid tokens).

    logits (B, T′, K); target (B, T′) int64 residual indices of the sampled stage; lengths (B,).
    """
    t = logits.shape[1]
    valid = torch.arange(t, device=logits.device).unsqueeze(0) < lengths.view(-1, 1)
    return F.cross_entropy(logits[valid], target[:, :t][valid])


class RefineTransformer(nn.Module):
    """Text prefix and pose codes → residual codes, stage by stage (see the module docstring)."""

    def __init__(self, config: RefineTransformerConfig):
        super().__init__()
        self.config = c = config
        if c.num_stages < 1 or c.codebook_size < 2:
            raise InputError(f"need ≥ 1 stage and ≥ 2 codes; got {c.num_stages}, {c.codebook_size}")
        self.cond_emb = nn.Linear(c.cond_dim, c.width)
        self.stage_emb = nn.Linear(c.num_stages, c.width)
        self.pose_emb = nn.Linear(TOKEN_DIM, c.width)
        self.blocks = nn.ModuleList(Block(c.width, c.heads, c.mlp_ratio, c.dropout) for _ in range(c.layers))
        self.apply(init_gpt_weights)
        self.codes = nn.Parameter(torch.randn(c.num_stages, c.codebook_size, c.width) * 0.02)
        self.register_buffer("pos", sinusoid_table(c.max_tokens, c.width), persistent=False)

    def init_pose_embedding(self, base: BaseTransformer, freeze: bool = True) -> None:
        """Copy the base model's ``tok_emb`` into ``pose_emb`` (and freeze it), as the reference (official code)."""
        if base.tok_emb.weight.shape != self.pose_emb.weight.shape:
            raise InputError(f"base width {base.config.width} ≠ refine width {self.config.width}: "
                             "cannot share the pose-code embedding")
        with torch.no_grad():
            self.pose_emb.weight.copy_(base.tok_emb.weight)
            self.pose_emb.bias.copy_(base.tok_emb.bias)
        self.pose_emb.requires_grad_(not freeze)

    def _history(self, residual: torch.Tensor, stage: torch.Tensor) -> torch.Tensor:
        """Σ_{j < stage[b]} E_j[residual[b, j, i]] → (B, T′, D)."""
        b, s, t = residual.shape
        out = torch.zeros(b, t, self.config.width, device=residual.device)
        for j in range(s):
            use = (stage > j).view(-1, 1, 1).to(out.dtype)
            if bool(use.any()):
                out = out + use * F.embedding(residual[:, j].clamp(0, self.config.codebook_size - 1),
                                              self.codes[j])
        return out

    def _check_cond(self, cond: torch.Tensor) -> None:
        c = self.config
        if cond.dim() != 3 or cond.shape[1:] != (c.cond_len, c.cond_dim):
            raise InputError(f"condition prefix must be (B, {c.cond_len}, {c.cond_dim}); "
                             f"got {tuple(cond.shape)}")

    def forward(self, cond: torch.Tensor, cond_mask: torch.Tensor, pose: torch.Tensor, residual: torch.Tensor,
                stage: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """Logits (B, T′, K) of stage ``stage[b]`` at every motion position.

        cond (B, L_c, D_text), cond_mask (B, L_c) bool, pose (B, T′, 392) multi-hot, residual (B, S, T′) int64
        (only stages < stage[b] are read), stage (B,) int64 in 0..S−1, lengths (B,) valid motion tokens.
        """
        c = self.config
        b, t = pose.shape[:2]
        self._check_cond(cond)
        if pose.shape[-1] != NUM_CODES or t > c.max_tokens:
            raise InputError(f"pose codes must be (B, ≤{c.max_tokens}, {NUM_CODES}); got {tuple(pose.shape)}")
        if residual.shape != (b, c.num_stages, t):
            raise InputError(f"residual codes must be (B, {c.num_stages}, {t}); got {tuple(residual.shape)}")
        if int(stage.min()) < 0 or int(stage.max()) >= c.num_stages:
            raise InputError(f"stage indices must be in 0..{c.num_stages - 1}; got {stage.tolist()}")
        rows = F.pad(pose.float(), (0, TOKEN_DIM - NUM_CODES))              # END/PAD bits zero
        motion = self.pose_emb(rows) + self._history(residual, stage) + self.pos[:t]
        stage_tok = self.stage_emb(F.one_hot(stage, c.num_stages).float()).unsqueeze(1)
        x = torch.cat([self.cond_emb(cond), stage_tok, motion], 1)          # (B, L_c + 1 + T′, D)
        valid = torch.cat([cond_mask, torch.ones(b, 1, dtype=torch.bool, device=pose.device),
                           torch.arange(t, device=pose.device).unsqueeze(0) < lengths.view(-1, 1)], 1)
        attend = valid[:, None, None, :]                                    # (B, 1, 1, M) keys
        for block in self.blocks:
            x = block(x, attend)
        h = x[:, c.cond_len + 1:]                                           # (B, T′, D)
        return torch.einsum("btd,bkd->btk", h, self.codes[stage])

    @torch.no_grad()
    def predict(self, cond: torch.Tensor, cond_mask: torch.Tensor, pose: torch.Tensor, lengths: torch.Tensor,
                *, greedy: bool = True, temperature: float = 1.0,
                generator: torch.Generator | Sequence[torch.Generator] | None = None,
                keep: torch.Tensor | None = None, keep_mask: torch.Tensor | None = None,
                guidance: float = 1.0) -> torch.Tensor:
        """Residual indices (B, S, T′) int64, stage by stage; positions ≥ lengths[b] are 0.

        ``keep`` (B, S, T′) with ``keep_mask`` (B, T′) bool: where the mask is True the given codes are used
        (and condition later stages) instead of predictions. ``guidance`` g ≠ 1 (ours; a refine trained with
        condition dropout): each stage's logits are u + g · (c − u) from the text's (c) and the null
        condition's (u) passes, run as one batch of 2B rows that share the stages chosen so far.
        """
        c = self.config
        b, t = pose.shape[:2]
        if not greedy and temperature <= 0:
            raise InputError(f"temperature must be > 0; got {temperature}")
        if (keep is None) != (keep_mask is None):
            raise InputError("keep and keep_mask go together")
        was_training = self.training
        self.eval()
        lengths = torch.as_tensor(lengths, dtype=torch.long, device=pose.device).view(-1)
        self._check_cond(cond)
        if not guidance > 0:
            raise InputError(f"guidance must be > 0 (1 = none); got {guidance}")
        guided = guidance != 1.0
        if guided:                                                          # rows: B texts, then B null
            null, null_mask = null_condition(cond, cond_mask)
            stages = _StagePasses(self, torch.cat([cond, null]), torch.cat([cond_mask, null_mask]),
                                  torch.cat([pose, pose]), torch.cat([lengths, lengths]))
        else:
            stages = _StagePasses(self, cond, cond_mask, pose, lengths)
        valid = stages.valid[:b, stages.valid.shape[1] - t:]                # (B, T′) real motion tokens
        residual = torch.zeros(b, c.num_stages, t, dtype=torch.long, device=pose.device)
        for s in range(c.num_stages):
            if guided:
                both = stages.logits(s, torch.cat([residual, residual])).float()     # (2B, T′, K)
                logits = both[b:] + guidance * (both[:b] - both[b:])
            else:
                logits = stages.logits(s, residual).float()
            if greedy:
                pick = logits.argmax(-1)
            else:   # noise of a fixed (max_tokens, K) per row and stage: draws do not depend on T′
                noise = gumbel_noise((b, c.max_tokens, c.codebook_size), generator, logits.device)[:, :t]
                pick = (logits / temperature + noise).argmax(-1)
            if keep is not None:
                pick = torch.where(keep_mask, keep[:, s].to(pick.device), pick)
            residual[:, s] = pick * valid
        self.train(was_training)
        return residual


class _StagePasses:
    """The S inference passes of :meth:`RefineTransformer.predict` over one batch, with what they share made once.

    Each pass is :meth:`RefineTransformer.forward` for one stage s (the same numbers up to float rounding;
    ``tests/model/test_refine_transformer.py`` checks the codes are the same) less three kinds of work whose results are
    never read: prefix positions that no sample of the batch uses (padded text tokens: keys masked for everyone,
    outputs unread) are left out; the text and pose-code embeddings and the position encoding are computed once
    and the earlier stages' code embeddings are summed as the stages go (the same additions in the same order as
    :meth:`RefineTransformer._history`); the last block runs attention queries and the MLP for the motion tokens
    only, and the stage-s logits are one matrix product with table E_s (not a per-sample gather of tables).
    """

    def __init__(self, model: RefineTransformer, cond: torch.Tensor, cond_mask: torch.Tensor, pose: torch.Tensor,
                 lengths: torch.Tensor):
        c = model.config
        self.model, (b, t) = model, pose.shape[:2]
        if pose.shape[-1] != NUM_CODES or t > c.max_tokens:
            raise InputError(f"pose codes must be (B, ≤{c.max_tokens}, {NUM_CODES}); got {tuple(pose.shape)}")
        used = cond_mask.any(0)                                             # (L_c,) prefix columns anyone reads
        used[0] = True
        cond, cond_mask = cond[:, used], cond_mask[:, used]                 # (B, L_c′, D_text), L_c′ ≤ L_c
        self.prefix = model.cond_emb(cond)                                  # (B, L_c′, D)
        rows = F.pad(pose.float(), (0, TOKEN_DIM - NUM_CODES))              # END/PAD bits zero
        self.pose = model.pose_emb(rows)                                    # (B, T′, D)
        self.history = torch.zeros(b, t, c.width, device=pose.device)       # Σ_{j<s} E_j[c_j]
        self.done = 0                                                       # stages summed into history
        self.valid = torch.cat([cond_mask, torch.ones(b, 1, dtype=torch.bool, device=pose.device),
                                torch.arange(t, device=pose.device).unsqueeze(0) < lengths.view(-1, 1)], 1)
        self.attend = self.valid[:, None, None, :]                          # (B, 1, 1, M) keys
        self.t = t

    def logits(self, s: int, residual: torch.Tensor) -> torch.Tensor:
        """Stage-s logits (B, T′, K) given residual (B, S, T′) with stages < s filled in."""
        m, c, t = self.model, self.model.config, self.t
        for j in range(self.done, s):
            self.history = self.history + F.embedding(residual[:, j].clamp(0, c.codebook_size - 1), m.codes[j])
        self.done = max(self.done, s)
        motion = self.pose + self.history + m.pos[:t]
        one_hot = F.one_hot(torch.full((motion.shape[0],), s, dtype=torch.long, device=motion.device),
                            c.num_stages).float()
        stage_tok = m.stage_emb(one_hot).unsqueeze(1)
        x = torch.cat([self.prefix, stage_tok, motion], 1)                  # (B, L_c′ + 1 + T′, D)
        for i, block in enumerate(m.blocks):
            x = block(x, self.attend, last=t if t and i == len(m.blocks) - 1 else None)
        return dense_linear(x[:, x.shape[1] - t:], m.codes[s])              # (B, T′, K)
