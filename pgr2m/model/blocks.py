"""Shared Transformer parts of the base and refine models (official code).

* :class:`Block` — pre-LayerNorm: ``x + Attn(LN1(x))``, then ``+ MLP(LN2(x))``; MLP = Linear → exact GELU →
  Linear → dropout; attention with separate query/key/value/proj Linears (bias), scores scaled by 1/√(D/H).
* :class:`KVCache` — pre-allocated keys/values per layer, so an autoregressive model pays one incremental step
  per new token instead of re-running the prefix; :func:`block_step` is that step for one block (one new token
  per sample, no autograd): plain tensor ops on :class:`StepWeights` read once per decoding run, no module
  calls — at batch 1 a step is a few dozen small ops, and their Python/dispatch cost matters as much as the
  matmuls. Its Linears are :class:`StepLinear`: for one CPU float32 row (B = 1) the matrix–vector product is
  NumPy's BLAS ``sgemv`` on the weight's own memory (OpenBLAS in NumPy's wheels), which on this project's AMD
  EPYC test machine is 1.6–2× faster than torch's MKL ``sgemm`` for these shapes
  (``bench/bench_generate.py`` prints both); it differs from :func:`torch.nn.functional.linear` only in float
  rounding (summation order), and is deterministic. In an int8 model (:func:`pgr2m.model.int8.quantize_int8_`,
  ``precision="int8"``) every Linear is an :class:`~pgr2m.model.int8.Int8Linear` and a step multiplies with its
  :class:`~pgr2m.model.int8.Int8Op` instead; the float32 path is unchanged.
* :func:`dense_linear` — ``F.linear`` for inference. A wide Linear (both dimensions ≥ :data:`WIDE_LINEAR`, i.e.
  the paper's sizes, not the built-in ``small`` model) on CPU float32 rows without autograd multiplies through
  oneDNN's matrix product instead of MKL's: on the AMD EPYC test machine 1.1–1.35× faster on one thread and
  1.1–2.3× on two for these shapes (32–1,888 rows), and its rows do not depend on how many rows are multiplied
  together or on the thread count (MKL's do: a row of a 2- or 3-row product rounds differently from the same row
  in a 4-row one). oneDNN's one-row kernel rounds differently from its many-row one, so one row is multiplied
  as two. Training and every narrower Linear keep ``F.linear``.
* :func:`sinusoid_table` — the fixed (not trained) sinusoidal position encoding both models use.
* :func:`init_gpt_weights` — Linear/Embedding N(0, 0.02) with zero bias, LayerNorm (1, 0).

Shapes: B batch, N new tokens, M attended tokens (cache + new), D width, H heads.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pgr2m.errors import InputError
from pgr2m.model.int8 import Int8Linear, Int8Op

__all__ = ["SelfAttention", "Block", "KVCache", "StepLinear", "StepWeights", "block_step", "step_linear",
           "sinusoid_table", "init_gpt_weights", "causal_attend", "dense_linear", "WIDE_LINEAR"]

#: a Linear at least this wide in both dimensions multiplies through oneDNN at inference (:func:`dense_linear`)
WIDE_LINEAR = 512


def _onednn_linear() -> object | None:
    """Return oneDNN's dense linear op when this torch has it (x86 builds with MKL-DNN), else None."""
    try:
        if torch.backends.mkldnn.is_available():
            return torch.ops.mkldnn._linear_pointwise
    except (AttributeError, RuntimeError):
        pass
    return None


_ONEDNN = _onednn_linear()


def dense_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """Return ``F.linear(x, weight, bias)``: x (..., in) → (..., out).

    A wide CPU float32 Linear at inference goes through oneDNN (see the module docstring), which differs from
    ``F.linear`` only in float rounding."""
    if (_ONEDNN is None or torch.is_grad_enabled() or x.device.type != "cpu" or x.dtype != torch.float32
            or weight.dtype != torch.float32 or min(weight.shape) < WIDE_LINEAR or not weight.is_contiguous()
            or (bias is not None and bias.dtype != torch.float32)):
        return F.linear(x, weight, bias)
    rows = x.reshape(-1, x.shape[-1])                                      # (N, in)
    if rows.shape[0] == 1:                 # the one-row kernel rounds differently: multiply the row twice
        y = _ONEDNN(rows.expand(2, -1).contiguous(), weight, bias, "none", [], "")[:1]
    else:
        y = _ONEDNN(rows, weight, bias, "none", [], "")
    return y.view(*x.shape[:-1], weight.shape[0])


def check_transformer_sizes(c) -> None:
    """Refuse (InputError) a Transformer config whose sizes cannot make a model.

    Zero or negative sizes, a width the heads do not divide, a dropout outside [0, 1): a config.json edited by
    hand, or a typo in code. A negative head count built a model whose first step raised inside PyTorch (an
    audit)."""
    for name in ("width", "layers", "heads", "mlp_ratio", "cond_dim", "cond_len", "max_tokens"):
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(f"{type(c).__name__}.{name} must be a whole number ≥ 1; got {v!r}")
    if c.width % c.heads:
        raise InputError(f"{type(c).__name__}: width {c.width} is not a multiple of heads {c.heads}")
    if not (isinstance(c.dropout, (int, float)) and math.isfinite(c.dropout) and 0.0 <= c.dropout < 1.0):
        raise InputError(f"{type(c).__name__}.dropout must be in [0, 1); got {c.dropout!r}")


class KVCache:
    """Keys and values of every layer, pre-allocated for ``capacity`` tokens and written in place.

    ``kv[l]`` (B, 2, H, cap, D/H) holds the keys (``kv[l][:, 0]``) and values (``kv[l][:, 1]``) of layer l.
    ``bias`` (B, 1, 1, cap) float is the additive attention mask of the key positions: 0 = real, −inf = padded
    (positions not yet written stay 0 and are never read); :meth:`attend` slices it for the next tokens.
    ``length`` counts the tokens written. A model writes layer by layer through :meth:`write` and calls
    :meth:`advance` once all layers have seen the new tokens. ``weights`` and ``ends`` are the model's: the
    per-layer :class:`StepWeights` and the input/output :class:`StepLinear` pair it decodes with, read once when
    it fills the prefix.
    """

    def __init__(self, layers: int, batch: int, heads: int, capacity: int, head_dim: int,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
        shape = (batch, 2, heads, capacity, head_dim)
        self.kv = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(layers)]
        self.bias = torch.zeros(batch, 1, 1, capacity, dtype=dtype, device=device)
        self.capacity = capacity
        self.length = 0
        self.weights: list[StepWeights] = []
        self.ends: tuple[StepLinear, ...] = ()

    def write(self, layer: int, kv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Store the new keys and values kv (B, 2, H, N, D/H) of one layer (one copy); return all so far.

        The keys and values so far are each (B, H, M, D/H), views of the buffer.
        """
        n = kv.shape[3]
        if self.length + n > self.capacity:
            raise ValueError(f"KV cache full: {self.length + n} tokens > capacity {self.capacity}")
        buf = self.kv[layer]
        buf.narrow(3, self.length, n).copy_(kv)
        return buf.narrow(3, 0, self.length + n).unbind(1)

    def attend(self, n: int) -> torch.Tensor:
        """Return the additive mask (B, 1, 1, M) of the keys that ``n`` new tokens see, M = length + n.

        Only right for a single new token (n = 1) or when the new tokens may see each other; several causal
        ones need :func:`causal_attend`."""
        return self.bias[..., : self.length + n]

    def advance(self, n: int, valid: torch.Tensor | None = None) -> None:
        """Mark ``n`` new tokens as written; ``valid`` (B, n) bool, default all real."""
        if valid is not None:
            self.bias[:, 0, 0, self.length: self.length + n].masked_fill_(~valid, float("-inf"))
        self.length += n

    @property
    def valid(self) -> torch.Tensor:
        """(B, length) bool: the written key positions that are real (not padded)."""
        return self.bias[:, 0, 0, : self.length] == 0


class SelfAttention(nn.Module):
    """Multi-head self-attention with a fused query/key/value projection."""

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not a multiple of heads {heads}")
        self.heads = heads
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(width, width)
        self.value = nn.Linear(width, width)
        self.proj = nn.Linear(width, width)
        self.attn_dropout = dropout
        self.resid_dropout = nn.Dropout(dropout)
        self._fused_qkv: tuple | None = None
        self._qkv8: nn.Module | None = None   # the fused query/key/value in int8 (pgr2m.model.int8), if quantised

    def _fused(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Return the query/key/value weights (3D, D) and biases (3D,) concatenated.

        They are made once and again only when a parameter changes: in place (its version counter) or
        replaced, moved or cast (``load_state_dict``, ``.to``, ``.double``: its storage)."""
        params = (self.query.weight, self.query.bias, self.key.weight, self.key.bias, self.value.weight,
                  self.value.bias)
        stamp = [(p.data_ptr(), p.dtype, p.device, p._version) for p in params]
        if self._fused_qkv is None or self._fused_qkv[0] != stamp:
            w = torch.cat([self.query.weight, self.key.weight, self.value.weight], 0)
            bias = torch.cat([self.query.bias, self.key.bias, self.value.bias], 0)
            self._fused_qkv = (stamp, w, bias)
        return self._fused_qkv[1], self._fused_qkv[2]

    def _heads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Query, key, value (B, H, N, D/H) each, and keys/values stacked (B, 2, H, N, D/H) for a cache.

        Without autograd one fused matmul whose output is viewed, not copied, into heads (cheaper incremental
        decoding); with autograd the three Linears and no stacked keys/values (None): the fused matmul gives
        the same outputs and weight gradients bit for bit but rounds the input gradient differently (one
        summation over 3D instead of three over D), so training keeps the three."""
        b, n, d = x.shape
        if torch.is_grad_enabled():
            q, k, v = (t.reshape(b, n, self.heads, d // self.heads).transpose(1, 2)
                       for t in (self.query(x), self.key(x), self.value(x)))
            return q, k, v, None
        fused = dense_linear(x, *self._fused()) if self._qkv8 is None else self._qkv8(x)
        qkv = fused.view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        return qkv[0], qkv[1], qkv[2], qkv[1:].transpose(0, 1)

    def forward(self, x: torch.Tensor, attend: torch.Tensor, cache: KVCache | None = None,
                layer: int = 0, last: int | None = None) -> torch.Tensor:
        """Attend: x (B, N, D) → (B, N, D).

        ``attend`` (B or 1, 1, N, M) is bool (True = query may look at key) or an additive float mask (0 or
        −inf, as :meth:`KVCache.attend`); returns (B, N, D). ``last`` = n: only the last n tokens ask
        (queries), all N still answer (keys/values): returns (B, n, D)."""
        q, k, v, kv = self._heads(x)
        if last is not None:
            q = q[:, :, -last:]
        if cache is not None:
            k, v = cache.write(layer, torch.stack((k, v), 1) if kv is None else kv)
        p = self.attn_dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attend, dropout_p=p)
        b, h, n, dh = y.shape
        y = _linear(y.transpose(1, 2).reshape(b, n, h * dh), self.proj)
        return F.dropout(y, self.resid_dropout.p, self.training) if self.training else y


class Block(nn.Module):
    """Pre-LN Transformer block (GELU MLP of ``mlp_ratio`` × width)."""

    def __init__(self, width: int, heads: int, mlp_ratio: int, dropout: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(width)
        self.ln2 = nn.LayerNorm(width)
        self.attn = SelfAttention(width, heads, dropout)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(),
                                 nn.Linear(mlp_ratio * width, width), nn.Dropout(dropout))

    def step_weights(self) -> StepWeights:
        """Collect the block's tensors for :func:`block_step` (the fused query/key/value remade if stale)."""
        a, fc, out = self.attn, self.mlp[0], self.mlp[2]
        qkv = StepLinear.of(*a._fused()) if a._qkv8 is None else a._qkv8.op
        return StepWeights(a.heads, self.ln1.eps, (self.ln1.weight, self.ln1.bias), qkv, step_linear(a.proj),
                           (self.ln2.weight, self.ln2.bias), step_linear(fc), step_linear(out))

    def forward(self, x: torch.Tensor, attend: torch.Tensor, cache: KVCache | None = None,
                layer: int = 0, last: int | None = None) -> torch.Tensor:
        """Run the block: x (B, N, D) → (B, N, D).

        ``last`` = n (eval only): the outputs of the last n tokens alone, (B, n, D), which a final block needs
        when only those are read (the others' attention and MLP are skipped).

        One path for training and inference: the layers' own functions called directly (the same operations as
        the modules' ``forward``, without their call overhead, which counts in decoding); the MLP's dropout
        only in training."""
        if self.training and last is not None:
            raise ValueError("Block(last=…) is an inference shortcut; call it in eval mode")
        ln1, ln2, fc, out = self.ln1, self.ln2, self.mlp[0], self.mlp[2]
        y = self.attn(F.layer_norm(x, ln1.normalized_shape, ln1.weight, ln1.bias, ln1.eps), attend, cache, layer,
                      last)
        x = (x if last is None else x[:, -last:]) + y
        h = F.layer_norm(x, ln2.normalized_shape, ln2.weight, ln2.bias, ln2.eps)
        m = _linear(F.gelu(_linear(h, fc)), out)
        return x + (F.dropout(m, self.mlp[3].p, True) if self.training else m)


class StepLinear(NamedTuple):
    """One Linear of a decoding step: weight (out, in), bias (out,) or None, and ``host``.

    ``host`` is the weight as a NumPy array on the same memory (CPU float32 weights; else None). Call it on
    x (B, in) → (B, out), no autograd."""

    weight: torch.Tensor
    bias: torch.Tensor | None
    host: np.ndarray | None

    @classmethod
    def of(cls, weight: torch.Tensor, bias: torch.Tensor | None = None) -> StepLinear:
        """Wrap ``weight`` and ``bias``, with a NumPy view when the weight is contiguous CPU float32."""
        cpu32 = weight.device.type == "cpu" and weight.dtype == torch.float32 and weight.is_contiguous()
        return cls(weight, bias, weight.detach().numpy() if cpu32 else None)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """``F.linear(x, weight, bias)``; one float32 row (B = 1) through NumPy's matrix–vector product."""
        if self.host is not None and x.shape[0] == 1 and x.dtype == torch.float32:
            y = torch.from_numpy(np.dot(self.host, x[0].numpy())).unsqueeze(0)        # (1, out)
            return y if self.bias is None else y.add_(self.bias)
        return dense_linear(x, self.weight, self.bias)


def _linear(x: torch.Tensor, m: nn.Module) -> torch.Tensor:
    """Apply a Linear without its module call: :func:`dense_linear` on an nn.Linear's weight, or an int8 one's op."""
    return m.op(x) if isinstance(m, Int8Linear) else dense_linear(x, m.weight, m.bias)


def step_linear(m: nn.Module) -> StepLinear | Int8Op:
    """Return what a decoding step multiplies with for the Linear ``m``: a :class:`StepLinear`, or int8's op."""
    return m.op if isinstance(m, Int8Linear) else StepLinear.of(m.weight, m.bias)


class StepWeights(NamedTuple):
    """The tensors of one :class:`Block` that :func:`block_step` uses (from :meth:`Block.step_weights`).

    LayerNorms as (weight, bias) pairs, Linears as :class:`StepLinear` (the query/key/value one fused,
    (3D, D) and (3D,)), or as :class:`~pgr2m.model.int8.Int8Op` in an int8 model."""

    heads: int
    eps: float
    ln1: tuple[torch.Tensor, torch.Tensor]
    qkv: StepLinear | Int8Op
    proj: StepLinear | Int8Op
    ln2: tuple[torch.Tensor, torch.Tensor]
    fc: StepLinear | Int8Op
    out: StepLinear | Int8Op


def block_step(x: torch.Tensor, w: StepWeights, cache: KVCache, layer: int,
               attend: torch.Tensor) -> torch.Tensor:
    """Run one new token per sample through one block in eval mode: x (B, D) → (B, D).

    The same operations (and numbers, up to float rounding at B = 1: see :class:`StepLinear`) as
    :meth:`Block.forward` on (B, 1, D) with ``cache``. The token's key/value is written at
    position ``cache.length`` (the caller advances the cache after the last layer); ``attend`` =
    ``cache.attend(1)`` (the same for every layer). Call without autograd."""
    b, d = x.shape
    h = F.layer_norm(x, (d,), w.ln1[0], w.ln1[1], w.eps)
    qkv = w.qkv(h).view(b, 3, w.heads, 1, d // w.heads)                # (B, q/k/v, H, 1, D/H), a view
    k, v = cache.write(layer, qkv[:, 1:])
    y = F.scaled_dot_product_attention(qkv[:, 0], k, v, attn_mask=attend)   # (B, H, 1, D/H)
    x = x + w.proj(y.reshape(b, d))
    h = F.layer_norm(x, (d,), w.ln2[0], w.ln2[1], w.eps)
    return x + w.out(F.gelu(w.fc(h)))


def causal_attend(n_query: int, n_key: int, key_valid: torch.Tensor | None = None) -> torch.Tensor:
    """Causal mask (B or 1, 1, N, M): query i (the last N of M positions) sees keys ≤ its position.

    ``key_valid`` (B, M) bool removes padded keys.
    """
    offset = n_key - n_query
    qi = torch.arange(n_query).unsqueeze(1) + offset
    kj = torch.arange(n_key).unsqueeze(0)
    attend = (kj <= qi).view(1, 1, n_query, n_key)
    if key_valid is not None:
        attend = attend & key_valid[:, None, None, :].to(attend.device)
    return attend


def sinusoid_table(n: int, width: int) -> torch.Tensor:
    """Return the fixed sinusoidal position encoding (n, width): sin on even, cos on odd channels."""
    pos = torch.arange(n, dtype=torch.float64).unsqueeze(1)
    freq = torch.exp(torch.arange(0, width, 2, dtype=torch.float64) * (-math.log(10000.0) / width))
    table = torch.zeros(n, width, dtype=torch.float64)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)[:, : width // 2]
    return table.float()


def init_gpt_weights(module: nn.Module) -> None:
    """N(0, 0.02) for Linear/Embedding weights, zero biases, LayerNorm (1, 0) — official code."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
