"""The Base Transformer (paper Sec. III-F, eq. 9; official code): text → pose-code frames.

Decoder-only GPT, pre-LN, causal over the whole sequence ``[L_c condition tokens | t motion tokens]``:

* condition tokens: ``cond_emb`` Linear(D_text → D) of the text prefix (sentence, keywords…), row 0 valid;
* motion tokens: ``tok_emb`` Linear(394 → D) of a 394-dim row = 392 pose codes + END (392) + PAD (393);
* a fixed sinusoidal position encoding added to **all** tokens (conditions included), as the reference;
* head: final LayerNorm + Linear(D → 394), no bias: N + 1 Bernoulli logits (+ the PAD column).

Training (official code): target = the (max_tokens + 1)-row block [codes… | END | PAD…]; input = its first rows
(teacher forcing); the logit at position L_c − 1 + i predicts row i; BCE-with-logits averaged over the rows
up to and including END (all 394 columns), then over the batch. Optional input corruption re-projected to
one code per category (:func:`corrupt_rows`).

Sampling (official code): per category one code (argmax, or a softmax sample at ``temperature``), END by sigmoid > 0.5.
A :class:`~pgr2m.model.blocks.KVCache` makes T′ steps cost T′ incremental steps (each a few plain tensor
ops per block, no module calls; a value is read back only for the END check; the loop runs in
``torch.inference_mode``); ``use_cache=False``
re-runs the whole prefix every step (the reference behaviour) and must give the same codes. Deviation: END is
ignored at step 0 (a motion has at least one token).

Classifier-free guidance (ours; the reference has none): a base trained with condition dropout (``pgr2m train
base --cond-drop p``: each sample's prefix replaced by :func:`null_condition` with probability p) can sample
with ``guidance`` g ≠ 1: logits = u + g · (c − u) from the conditional (c) and null-condition (u) passes, run
as one batch of 2B (one cache).

Shapes: B batch, L_c prefix length, T′ (Tl) pose-code frames, R = max_tokens + 1 rows, D width.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from pgr2m.errors import InputError
from pgr2m.model.blocks import (
    Block,
    KVCache,
    block_step,
    causal_attend,
    check_transformer_sizes,
    init_gpt_weights,
    sinusoid_table,
    step_linear,
)
from pgr2m.posecodes import CATEGORIES, NUM_CODES

__all__ = [
    "BaseTransformerConfig", "BASE_CONFIGS", "BaseTransformer", "BaseSample",
    "END", "PAD", "TOKEN_DIM", "token_rows", "category_codes", "project_to_codes", "corrupt_rows",
    "base_loss", "gumbel_noise", "null_condition", "drop_conditions",
]

END = NUM_CODES          # 392: the END column (paper's N + 1)
PAD = NUM_CODES + 1      # 393: the PAD column (code only, official code)
TOKEN_DIM = NUM_CODES + 2  # 394


@dataclass(frozen=True)
class BaseTransformerConfig:
    """Sizes of the Base Transformer (defaults: the paper's, official code)."""

    width: int = 1024          # embed_dim_gpt 1024 (official code)
    layers: int = 18           # 9 "trans_base" + 9 "trans_head" blocks (official code)
    heads: int = 16            # n_head_gpt 16, 64 per head (official code)
    mlp_ratio: int = 4         # ff_rate 4 (official code)
    dropout: float = 0.1       # drop_out_rate 0.1 (official code)
    cond_dim: int = 512        # clip_dim 512: CLIP ViT-B/32 (official code); set from the text encoder
    cond_len: int = 12         # sentence + 11 keywords (official code); 1 = sentence only (KIT †)
    max_tokens: int = 50       # 50 code frames = 200 frames; block size 62 = 12 + 50 (official code)
    use_keywords: bool = False  # prefix = sentence + keywords (the paper) or sentence + text tokens (ours)

    def __post_init__(self) -> None:
        check_transformer_sizes(self)


BASE_CONFIGS: dict[str, BaseTransformerConfig] = {
    "paper": BaseTransformerConfig(),
    # trains on a 2-core CPU in about an hour; MiniLM text (384-d): sentence + up to 15 word tokens
    "small": BaseTransformerConfig(width=256, layers=4, heads=4, dropout=0.1, cond_dim=384, cond_len=16),
    "tiny": BaseTransformerConfig(width=32, layers=2, heads=2, dropout=0.0, cond_dim=16, cond_len=4,
                                  max_tokens=12),
}


class BaseSample(NamedTuple):
    """Sampled pose codes: codes (B, T′, 392) bool (rows ≥ lengths[b] all False), lengths (B,) int64."""

    codes: torch.Tensor
    lengths: torch.Tensor


# ---------------------------------------------------------------------------------------- token layout

def _category_table() -> tuple[torch.Tensor, torch.Tensor]:
    """Return the code ids per category, padded to the widest one, and each category's first code id.

    The ids are (C, max bins) int64 — padding points at column 392, which :func:`category_codes` fills with
    −inf — and the first ids (C,).
    """
    width = max(c.num_bins for c in CATEGORIES)
    table = torch.full((len(CATEGORIES), width), NUM_CODES, dtype=torch.long)
    for i, c in enumerate(CATEGORIES):
        table[i, : c.num_bins] = torch.arange(c.code_start, c.code_start + c.num_bins)
    return table, torch.tensor([c.code_start for c in CATEGORIES])


_TABLE, _STARTS = _category_table()


def category_codes(scores: torch.Tensor) -> torch.Tensor:
    """Pick the best code of every category: (…, ≥ P) scores → (…, C) int64 code ids.

    The argmax within each category (ties go to the lower code), in a handful of tensor ops, no loop over
    categories.
    """
    scores = scores[..., :NUM_CODES]
    lead = scores.shape[:-1]
    pad = scores.new_full((*lead, 1), float("-inf"))                   # column 392: never picked
    bins = torch.cat([scores, pad], -1).index_select(-1, _TABLE.view(-1).to(scores.device))
    bins = bins.view(*lead, *_TABLE.shape).argmax(-1)                    # (…, 70) bin within its category
    return bins + _STARTS.to(scores.device)


def project_to_codes(values: torch.Tensor) -> torch.Tensor:
    """One code per category: (…, ≥392) scores → (…, 392) one-hot per category (float, exactly 70 ones)."""
    scores = values[..., :NUM_CODES]
    return torch.zeros_like(scores).scatter_(-1, category_codes(scores), 1.0)


def token_rows(codes: torch.Tensor, lengths: torch.Tensor, rows: int) -> torch.Tensor:
    """Lay out the (B, rows, 394) block: codes for i < n, END at row n, PAD after (official code).

    codes (B, T′, 392) bool/float with T′ ≥ max(lengths); lengths (B,) with n < rows.
    """
    b = codes.shape[0]
    if codes.shape[-1] != NUM_CODES:
        raise InputError(f"pose codes need {NUM_CODES} columns; got shape {tuple(codes.shape)}")
    if int(lengths.max()) >= rows:
        raise InputError(f"a sequence of {int(lengths.max())} tokens does not fit {rows} rows (END included)")
    out = torch.zeros(b, rows, TOKEN_DIM)
    t = min(codes.shape[1], rows)
    i = torch.arange(rows).unsqueeze(0)                      # (1, R)
    n = lengths.view(-1, 1)
    out[:, :t, :NUM_CODES] = codes[:, :t].float() * (i[:, :t] < n).unsqueeze(-1)
    out[..., END] = (i == n).float()
    out[..., PAD] = (i > n).float()
    return out


def null_condition(cond: torch.Tensor, cond_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the "no text" prefix of the same shape, (B, L_c, D_text) and (B, L_c): zeros, row 0 valid."""
    mask = torch.zeros_like(cond_mask)
    mask[:, 0] = True
    return torch.zeros_like(cond), mask


def drop_conditions(cond: torch.Tensor, cond_mask: torch.Tensor, p: float,
                    generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Condition dropout for guidance training: each sample's prefix → :func:`null_condition` with prob. ``p``."""
    if p <= 0:
        return cond, cond_mask
    drop = torch.rand(cond.shape[0], generator=generator) < p                  # (B,)
    null, null_mask = null_condition(cond, cond_mask)
    return (torch.where(drop[:, None, None], null, cond), torch.where(drop[:, None], null_mask, cond_mask))


def corrupt_rows(rows: torch.Tensor, pkeep: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """Corrupt rows (B, R, 394) for scheduled sampling (official code).

    Each entry is kept with probability ``pkeep``, else N(0, 1); then each category is re-projected to a
    one-hot by argmax and END/PAD to value > 0.
    """
    keep = torch.rand(rows.shape, generator=generator) < pkeep
    noisy = torch.where(keep, rows, torch.randn(rows.shape, generator=generator))
    out = torch.zeros_like(rows)
    motion = rows[..., NUM_CODES:].sum(-1, keepdim=True) == 0      # END/PAD rows keep no codes
    out[..., :NUM_CODES] = project_to_codes(noisy) * motion
    out[..., NUM_CODES:] = (noisy[..., NUM_CODES:] > 0).float()
    return out


def base_loss(logits: torch.Tensor, target: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """BCE-with-logits over rows 0..n_b (END included), all 394 columns; per-sample mean, then batch mean.

    logits, target (B, R, 394); lengths (B,) motion tokens per sample.
    """
    r = logits.shape[1]
    bce = F.binary_cross_entropy_with_logits(logits, target[:, :r], reduction="none").mean(-1)  # (B, R)
    valid = (torch.arange(r, device=logits.device).unsqueeze(0) <= lengths.view(-1, 1)).float()
    return ((bce * valid).sum(1) / valid.sum(1)).mean()


def gumbel_noise(shape: tuple[int, ...], generator: torch.Generator | Sequence[torch.Generator] | None,
                 device: torch.device | str = "cpu") -> torch.Tensor:
    """Gumbel(0, 1) noise of ``shape`` (B, …): argmax(logits/T + noise) is a softmax(logits/T) sample.

    With a list of B generators, row b is drawn from generator b alone (shape[1:] values per call), so a row's
    draws do not depend on which other rows share its batch.
    """
    if generator is None or isinstance(generator, torch.Generator):
        u = torch.rand(shape, generator=generator)
    else:
        if len(generator) != shape[0]:
            raise InputError(f"{len(generator)} generators for a batch of {shape[0]}")
        u = torch.stack([torch.rand(shape[1:], generator=g) for g in generator])
    return -torch.log(-torch.log(u.clamp_(1e-20, 1.0 - 1e-7))).to(device)


# ---------------------------------------------------------------------------------------------- model

class BaseTransformer(nn.Module):
    """Text prefix → pose-code frames, autoregressive (see the module docstring)."""

    def __init__(self, config: BaseTransformerConfig):
        super().__init__()
        self.config = c = config
        if c.cond_len < 1 or c.max_tokens < 1:
            raise InputError(f"cond_len and max_tokens must be ≥ 1; got {c.cond_len}, {c.max_tokens}")
        self.block_size = c.cond_len + c.max_tokens
        self.cond_emb = nn.Linear(c.cond_dim, c.width)
        self.tok_emb = nn.Linear(TOKEN_DIM, c.width)
        self.blocks = nn.ModuleList(Block(c.width, c.heads, c.mlp_ratio, c.dropout) for _ in range(c.layers))
        self.ln_f = nn.LayerNorm(c.width)
        self.head = nn.Linear(c.width, TOKEN_DIM, bias=False)
        self.apply(init_gpt_weights)
        self.register_buffer("pos", sinusoid_table(self.block_size, c.width), persistent=False)

    def _check_cond(self, cond: torch.Tensor, cond_mask: torch.Tensor) -> None:
        c = self.config
        if cond.dim() != 3 or cond.shape[1:] != (c.cond_len, c.cond_dim):
            raise InputError(f"condition prefix must be (B, {c.cond_len}, {c.cond_dim}); "
                             f"got {tuple(cond.shape)}")
        if cond_mask.shape != cond.shape[:2] or not bool(cond_mask[:, 0].all()):
            raise InputError("condition mask must be (B, L_c) bool with row 0 (the sentence) valid")

    def _run(self, x: torch.Tensor, attend: torch.Tensor, cache: KVCache | None) -> torch.Tensor:
        for i, block in enumerate(self.blocks):
            x = block(x, attend, cache, i)
        return self.head(self.ln_f(x))

    def forward(self, cond: torch.Tensor, cond_mask: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """cond (B, L_c, D_text), cond_mask (B, L_c), rows (B, t, 394), t ≤ max_tokens → logits (B, t + 1, 394).

        Output i is the prediction of row i (from the prefix and rows < i); output 0 is read at the last valid
        prefix position (the reference's position L_c − 1 when the prefix is full).
        """
        self._check_cond(cond, cond_mask)
        p, t = cond.shape[1], rows.shape[1]
        if t > self.config.max_tokens:
            raise InputError(f"{t} input rows exceed max_tokens {self.config.max_tokens}")
        x = torch.cat([self.cond_emb(cond), self.tok_emb(rows)], 1) + self.pos[: p + t]
        valid = torch.cat([cond_mask, torch.ones(rows.shape[:2], dtype=torch.bool, device=rows.device)], 1)
        logits = self._run(x, causal_attend(p + t, p + t, valid), None)
        return torch.cat([self._last_prefix(logits, cond_mask).unsqueeze(1), logits[:, p:]], 1)

    @staticmethod
    def _last_prefix(logits: torch.Tensor, cond_mask: torch.Tensor) -> torch.Tensor:
        """Row 0 is predicted at the last *valid* prefix position (B, 394) (padded prefixes end early)."""
        last = cond_mask.long().cumsum(1).argmax(1)                      # index of the last True
        return logits[torch.arange(logits.shape[0], device=logits.device), last]

    # ------------------------------------------------------------------ incremental decoding (KV cache)

    @torch.no_grad()
    def start_cache(self, cond: torch.Tensor, cond_mask: torch.Tensor) -> tuple[KVCache, torch.Tensor]:
        """Run the prefix once; returns the cache and the logits (B, 394) of row 0 (no autograd).

        The cache also keeps the blocks' :class:`~pgr2m.model.blocks.StepWeights` (``cache.weights``)
        and the token embedding and head (``cache.ends``) for :meth:`step_cache`: the parameters are read here,
        once per decoding run."""
        self._check_cond(cond, cond_mask)
        c = self.config
        b, p = cond.shape[:2]
        cache = KVCache(c.layers, b, c.heads, self.block_size, c.width // c.heads, cond.dtype, cond.device)
        x = self.cond_emb(cond) + self.pos[:p]
        logits = self._run(x, causal_attend(p, p, cond_mask), cache)
        cache.advance(p, cond_mask)
        cache.weights = [block.step_weights() for block in self.blocks]
        cache.ends = (step_linear(self.tok_emb), step_linear(self.head))
        return cache, self._last_prefix(logits, cond_mask)

    @torch.no_grad()
    def step_cache(self, cache: KVCache, row: torch.Tensor) -> torch.Tensor:
        """Feed one row (B, 394); returns the logits (B, 394) of the next row (no autograd).

        The same numbers as re-running the prefix (up to float rounding), as a few plain tensor ops per block
        (:func:`~pgr2m.model.blocks.block_step`): no syncs, no branches on the data."""
        embed, head = cache.ends
        x = embed(row) + self.pos[cache.length]                                                 # (B, D)
        attend = cache.attend(1)
        for i, w in enumerate(cache.weights):
            x = block_step(x, w, cache, i, attend)
        cache.advance(1)
        ln = self.ln_f
        return head(F.layer_norm(x, ln.normalized_shape, ln.weight, ln.bias, ln.eps))

    # -------------------------------------------------------------------------------------- sampling

    def sample(self, cond: torch.Tensor, cond_mask: torch.Tensor, *, lengths: torch.Tensor | None = None,
               max_tokens: int | None = None, greedy: bool = True, temperature: float = 1.0,
               generator: torch.Generator | Sequence[torch.Generator] | None = None,
               use_cache: bool = True, guidance: float = 1.0, context: torch.Tensor | None = None) -> BaseSample:
        """Autoregressive pose codes for a batch of prefixes.

        ``context`` (B, T′_c, 392): the first T′_c rows are these codes, fed instead of sampled (a motion continued
        from the end of another; they count in ``lengths`` and are returned as given), then sampling goes on.

        ``lengths`` (B,) forces each sample's token count (END is then ignored); otherwise a sample ends at
        its first END (never at step 0) or at ``max_tokens``. Greedy = per-category argmax; otherwise a
        softmax sample per category at ``temperature`` from ``generator`` (Gumbel-max; seeded = repeatable).
        Runs in ``torch.inference_mode`` (no autograd bookkeeping per op: about a tenth of a batch-1 step);
        the returned tensors are ordinary ones. ``guidance`` ≠ 1: classifier-free guidance (module docstring;
        only meaningful for a base trained with condition dropout).
        """
        c = self.config
        b = cond.shape[0]
        limit = int(max_tokens or c.max_tokens)
        if lengths is not None:
            lengths = torch.as_tensor(lengths, dtype=torch.long).view(-1)
            if lengths.shape[0] != b or int(lengths.min()) < 1:
                raise InputError(f"lengths must be {b} positive token counts; got {lengths.tolist()}")
            limit = int(lengths.max())
        if not 1 <= limit <= c.max_tokens:
            raise InputError(f"a motion of {limit} tokens is outside 1..{c.max_tokens} for this model")
        if not greedy and temperature <= 0:
            raise InputError(f"temperature must be > 0; got {temperature}")
        if not guidance > 0:
            raise InputError(f"guidance must be > 0 (1 = none); got {guidance}")
        if context is not None and (context.dim() != 3 or context.shape[0] != b or context.shape[2] != NUM_CODES
                                    or context.shape[1] >= limit):
            raise InputError(f"context must be (B={b}, C < {limit}, {NUM_CODES}) pose codes; "
                             f"got {tuple(context.shape)}")
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                codes, out_len = self._decode(cond, cond_mask, lengths, limit, greedy, temperature, generator,
                                              use_cache, float(guidance), context)
        finally:
            self.train(was_training)
        return BaseSample(codes.clone(), out_len.clone())

    def _decode(self, cond: torch.Tensor, cond_mask: torch.Tensor, lengths: torch.Tensor | None, limit: int,
                greedy: bool, temperature: float, generator,
                use_cache: bool, guidance: float = 1.0,
                context: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Run the sampling loop of :meth:`sample` (arguments checked): codes (B, T′, 392), lengths (B,).

        A step is a few tensor ops around :meth:`step_cache` (codes by :func:`category_codes`, scattered into
        the pre-allocated rows); only END sampling reads a value back, to stop once every sample has ended.
        Rows after a sample's END are still filled (they never reach the other samples nor the result).
        """
        b, device = cond.shape[0], cond.device
        guided = guidance != 1.0
        if guided:                          # conditional and null-condition passes as one batch of 2B
            null, null_mask = null_condition(cond, cond_mask)
            cond, cond_mask = torch.cat([cond, null]), torch.cat([cond_mask, null_mask])
        rows = torch.zeros(cond.shape[0], limit, TOKEN_DIM, dtype=cond.dtype, device=device)
        out_len = torch.full((b,), limit, dtype=torch.long, device=device)
        cache, logits = self.start_cache(cond, cond_mask) if use_cache else (None, None)
        n_ctx = 0 if context is None else int(context.shape[1])
        if n_ctx:
            rows[:, :n_ctx, :NUM_CODES] = context.to(rows.dtype).repeat(2 if guided else 1, 1, 1)
        for t in range(limit):
            if not use_cache:
                logits = self.forward(cond, cond_mask, rows[:, :t])[:, -1]
            if guided:
                c, u = logits[:b], logits[b:]
                logits = u + guidance * (c - u)
            if t < n_ctx:                                       # a context row: fed as given
                if use_cache and t + 1 < limit:
                    logits = self.step_cache(cache, rows[:, t])
                continue
            if lengths is None and t > n_ctx:
                out_len.masked_fill_((logits[:, END] > 0) & (out_len == limit), t)   # first END ends it
                if bool((out_len < limit).all()):
                    break
            scores = logits[:, :NUM_CODES].float()
            if not greedy:
                scores = scores / temperature + gumbel_noise(scores.shape, generator, scores.device)
            picked = category_codes(scores)
            rows[:b, t].scatter_(-1, picked, 1.0)
            if guided:
                rows[b:, t].scatter_(-1, picked, 1.0)           # both passes continue from the same codes
            if use_cache and t + 1 < limit:
                logits = self.step_cache(cache, rows[:, t])
        if lengths is not None:
            out_len = lengths.to(device)
        n = int(out_len.max())
        codes = rows[:b, :n, :NUM_CODES] > 0.5
        codes &= (torch.arange(n, device=device).view(1, -1, 1) < out_len.view(-1, 1, 1))
        return codes, out_len
