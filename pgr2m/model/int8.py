"""Dynamic int8 Linears for inference: the ``precision="int8"`` of the base and refine Transformers.

A weight (out, in) is stored as int8 with one symmetric scale per output row (max |w| / 127, zero point 0);
each call quantises its input to uint8 with one scale and zero point of its own (per tensor, from the input's
min and max: "dynamic"), multiplies in integers (FBGEMM on x86, through ``torch.ops.quantized.linear_dynamic``)
and returns float32 with the float32 bias added. On x86 the input uses 7 of its 8 bits (``reduce_range``), as
PyTorch's own dynamic quantisation does there: FBGEMM's AVX2 kernel adds pairs of uint8 × int8 products in
16 bits, which full-range inputs could overflow.

Measured on the project's 2-core AMD EPYC (AVX2, no AVX-512/AMX; one thread): a 1024 → 4096 Linear took
0.3 ms in int8 against 2.2–2.5 ms in float32 at batch 1 and 5 ms against 13–15 ms at batch 32; at 1600 rows
(a refine pass) 0.23 s against 0.32 s. torch's weight-only ``_weight_int8pack_mm`` was slower than float32 on
that CPU (7.5 ms at batch 1), so it is not used. The error is about 2 % of the output's norm per Linear on
random weights and inputs.

:func:`quantize_int8_` swaps every :class:`torch.nn.Linear` of a module for an :class:`Int8Linear` (in place;
the float32 weights are dropped) and gives each attention block one fused query/key/value int8 Linear, as the
float32 path fuses them. The result is for inference only: no gradients, no ``state_dict`` of the int8 weights.
"""

from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import torch
from torch import nn

from pgr2m.errors import InputError

__all__ = ["Int8Op", "Int8Linear", "quantize_int8_", "int8_available"]

# PyTorch 2.13 marks its quantised tensor types deprecated (a UserWarning when one is made); building the
# packed weight needs one, for a moment, so that one warning is silenced where it is made.
_DEPRECATION = r"torch\.quantize_per_tensor, torch\.quantize_per_channel"


def int8_available() -> str | None:
    """Say why int8 inference cannot run here (None when it can)."""
    engine = torch.backends.quantized.engine
    if engine not in ("x86", "fbgemm", "qnnpack", "onednn"):
        return (f"this PyTorch build has no quantised CPU engine (engine {engine!r}, supported "
                f"{torch.backends.quantized.supported_engines}); use precision 'fp32'")
    return None


class Int8Op(NamedTuple):
    """A packed int8 weight (and float32 bias) called on float32 x (…, in) → (…, out), no autograd."""

    packed: Any
    reduce_range: bool

    @classmethod
    def of(cls, weight: torch.Tensor, bias: torch.Tensor | None = None) -> Int8Op:
        """Quantise ``weight`` (out, in) per output row and pack it with ``bias`` (out,) or None."""
        why = int8_available()
        if why:
            raise InputError(why)
        w = weight.detach().float().cpu().contiguous()
        scale = (w.abs().amax(1) / 127.0).clamp_min(1e-12).double()
        zero = torch.zeros(w.shape[0], dtype=torch.long)
        b = None if bias is None else bias.detach().float().cpu().contiguous()
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_DEPRECATION, category=UserWarning)
            q = torch.quantize_per_channel(w, scale, zero, 0, torch.qint8)
            packed = torch.ops.quantized.linear_prepack(q, b)
        return cls(packed, torch.backends.quantized.engine in ("x86", "fbgemm"))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """``x Wᵀ + b`` with W in int8 and x quantised to 8 bits for this call."""
        return torch.ops.quantized.linear_dynamic(x, self.packed, self.reduce_range)


class Int8Linear(nn.Module):
    """Inference stand-in for an :class:`torch.nn.Linear`: its weight in int8 (:class:`Int8Op`)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None = None):
        super().__init__()
        self.out_features, self.in_features = weight.shape
        self.op = Int8Op.of(weight, bias)

    @classmethod
    def from_linear(cls, linear: nn.Linear) -> Int8Linear:
        """Quantise ``linear``'s weight and bias."""
        return cls(linear.weight, linear.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the int8 Linear to x (…, in) → (…, out)."""
        return self.op(x)

    def extra_repr(self) -> str:
        """Describe the layer as ``print(model)`` shows it."""
        return f"in_features={self.in_features}, out_features={self.out_features}, int8"


def quantize_int8_(module: nn.Module) -> nn.Module:
    """Replace every :class:`torch.nn.Linear` inside ``module`` by an :class:`Int8Linear`, in place; return it.

    Attention blocks (:class:`pgr2m.model.blocks.SelfAttention`) also get their fused query/key/value weight as
    one int8 Linear (``_qkv8``), quantised from the concatenated float32 weights (per output row, so the same
    numbers as the three separately). The module is put in eval mode."""
    from pgr2m.model.blocks import SelfAttention

    for m in list(module.modules()):
        if isinstance(m, SelfAttention) and m._qkv8 is None:
            m._qkv8 = Int8Linear(*m._fused())
            m._fused_qkv = None
    for m in list(module.modules()):
        for name, child in list(m.named_children()):
            if isinstance(child, nn.Linear):
                setattr(m, name, Int8Linear.from_linear(child))
    return module.eval()
