"""Shared Transformer parts of the base and refine models (architecture.md §4.1, §5.1).

* :class:`Block` — pre-LayerNorm: ``x + Attn(LN1(x))``, then ``+ MLP(LN2(x))``; MLP = Linear → exact GELU →
  Linear → dropout; attention with separate query/key/value/proj Linears (bias), scores scaled by 1/√(D/H).
* :class:`KVCache` — pre-allocated keys/values per layer, so an autoregressive model pays one incremental step
  per new token instead of re-running the prefix.
* :func:`sinusoid_table` — the fixed (not trained) sinusoidal position encoding both models use.
* :func:`init_gpt_weights` — Linear/Embedding N(0, 0.02) with zero bias, LayerNorm (1, 0).

Shapes: B batch, N new tokens, M attended tokens (cache + new), D width, H heads.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["SelfAttention", "Block", "KVCache", "sinusoid_table", "init_gpt_weights", "causal_attend"]


class KVCache:
    """Keys and values of every layer, pre-allocated for ``capacity`` tokens: k[l], v[l] (B, H, cap, D/H).

    ``valid`` (B, capacity) marks real (not padded) key positions; ``length`` counts the tokens written.
    A model writes layer by layer through :meth:`write` and calls :meth:`advance` once all layers have seen
    the new tokens.
    """

    def __init__(self, layers: int, batch: int, heads: int, capacity: int, head_dim: int,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
        shape = (batch, heads, capacity, head_dim)
        self.k = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(layers)]
        self.v = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(layers)]
        self.valid = torch.zeros(batch, capacity, dtype=torch.bool, device=device)
        self.capacity = capacity
        self.length = 0

    def write(self, layer: int, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Store the new k, v (B, H, N, D/H) of one layer; return all keys/values so far (B, H, M, D/H)."""
        n = k.shape[2]
        stop = self.length + n
        if stop > self.capacity:
            raise ValueError(f"KV cache full: {stop} tokens > capacity {self.capacity}")
        self.k[layer][:, :, self.length: stop] = k
        self.v[layer][:, :, self.length: stop] = v
        return self.k[layer][:, :, :stop], self.v[layer][:, :, :stop]

    def advance(self, n: int, valid: torch.Tensor | None = None) -> None:
        """Mark ``n`` new tokens as written; ``valid`` (B, n) bool, default all real."""
        if valid is not None:
            self.valid[:, self.length: self.length + n] = valid
        else:
            self.valid[:, self.length: self.length + n] = True
        self.length += n


class SelfAttention(nn.Module):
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
        self._fused: tuple | None = None

    def _qkv(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Query, key, value (B, N, D). Without autograd one fused matmul (weights concatenated once and
        re-concatenated only when a parameter changes), which makes incremental decoding cheaper."""
        if torch.is_grad_enabled():
            return self.query(x), self.key(x), self.value(x)
        params = (self.query.weight, self.query.bias, self.key.weight, self.key.bias, self.value.weight,
                  self.value.bias)
        stamp = tuple((id(p), p._version) for p in params)
        if self._fused is None or self._fused[0] != stamp:
            w = torch.cat([self.query.weight, self.key.weight, self.value.weight], 0)
            bias = torch.cat([self.query.bias, self.key.bias, self.value.bias], 0)
            self._fused = (stamp, w, bias)
        return F.linear(x, self._fused[1], self._fused[2]).chunk(3, dim=-1)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape                                     # (B, N, D) → (B, H, N, D/H)
        return x.reshape(b, n, self.heads, d // self.heads).transpose(1, 2)

    def forward(self, x: torch.Tensor, attend: torch.Tensor, cache: KVCache | None = None,
                layer: int = 0) -> torch.Tensor:
        """x (B, N, D); attend (B or 1, 1, N, M) bool, True = query may look at key; returns (B, N, D)."""
        q, k, v = (self._split(t) for t in self._qkv(x))
        if cache is not None:
            k, v = cache.write(layer, k, v)
        p = self.attn_dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attend, dropout_p=p)
        b, h, n, dh = y.shape
        y = F.linear(y.transpose(1, 2).reshape(b, n, h * dh), self.proj.weight, self.proj.bias)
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

    def forward(self, x: torch.Tensor, attend: torch.Tensor, cache: KVCache | None = None,
                layer: int = 0) -> torch.Tensor:
        x = x + self.attn(self.ln1(x), attend, cache, layer)
        if self.training:
            return x + self.mlp(self.ln2(x))
        fc, out = self.mlp[0], self.mlp[2]            # the same layers without the module-call overhead
        return x + F.linear(F.gelu(F.linear(self.ln2(x), fc.weight, fc.bias)), out.weight, out.bias)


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
    """Fixed sinusoidal position encoding (n, width): sin on even, cos on odd channels."""
    pos = torch.arange(n, dtype=torch.float64).unsqueeze(1)
    freq = torch.exp(torch.arange(0, width, 2, dtype=torch.float64) * (-math.log(10000.0) / width))
    table = torch.zeros(n, width, dtype=torch.float64)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)[:, : width // 2]
    return table.float()


def init_gpt_weights(module: nn.Module) -> None:
    """N(0, 0.02) for Linear/Embedding weights, zero biases, LayerNorm (1, 0) — architecture.md §4.1."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
