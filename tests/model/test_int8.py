"""Dynamic int8 Linears (pgr2m.model.int8): close to float32, swapped into a Transformer, cached = uncached."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from torch import nn

from pgr2m.model.base_transformer import BASE_CONFIGS, TOKEN_DIM, BaseTransformer
from pgr2m.model.blocks import SelfAttention, StepLinear
from pgr2m.model.int8 import Int8Linear, Int8Op, int8_available, quantize_int8_

pytestmark = pytest.mark.skipif(int8_available() is not None, reason=str(int8_available()))


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


@pytest.mark.parametrize("bias", [True, False])
def test_int8_linear_is_close_to_the_float32_one_on_2d_and_3d_inputs(bias):
    torch.manual_seed(0)
    lin = nn.Linear(96, 160, bias=bias)
    q = Int8Linear.from_linear(lin)
    for x in (torch.randn(1, 96), torch.randn(7, 96), torch.randn(3, 5, 96)):
        with torch.no_grad():
            want = lin(x)
        got = q(x)
        assert got.shape == want.shape and got.dtype == torch.float32 and torch.isfinite(got).all()
        assert _rel(got, want) < 0.03                       # 8-bit weights and inputs: ~1–2 % per Linear
        assert torch.equal(q(x), got)                       # deterministic
    assert "int8" in repr(q) and (q.in_features, q.out_features) == (96, 160)


def test_making_int8_weights_raises_no_deprecation_warning():
    # a fresh process: PyTorch warns about its quantised tensors once per process, so only a first use can tell
    code = ("import torch; from pgr2m.model.int8 import Int8Op; "
            "Int8Op.of(torch.randn(8, 4), torch.zeros(8))(torch.randn(2, 4))")
    done = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and "deprecated" not in done.stderr, done.stderr


def test_quantize_swaps_every_linear_and_fuses_query_key_value():
    torch.manual_seed(0)
    model = BaseTransformer(BASE_CONFIGS["tiny"])
    n_linear = sum(isinstance(m, nn.Linear) for m in model.modules())
    quantize_int8_(model)
    assert not any(isinstance(m, nn.Linear) for m in model.modules())
    attn = [m for m in model.modules() if isinstance(m, SelfAttention)]
    assert sum(isinstance(m, Int8Linear) for m in model.modules()) == n_linear + len(attn)
    assert all(a._qkv8.out_features == 3 * a._qkv8.in_features for a in attn)
    w = model.blocks[0].step_weights()
    assert all(isinstance(f, Int8Op) for f in (w.qkv, w.proj, w.fc, w.out))
    assert not model.training


def test_int8_transformer_follows_the_float32_one_and_its_cache_matches_the_full_pass():
    torch.manual_seed(0)
    ref = BaseTransformer(BASE_CONFIGS["tiny"]).eval()
    q = BaseTransformer(BASE_CONFIGS["tiny"])
    q.load_state_dict(ref.state_dict())
    quantize_int8_(q)
    c = ref.config
    cond = torch.randn(2, c.cond_len, c.cond_dim)
    mask = torch.ones(2, c.cond_len, dtype=torch.bool)
    rows = (torch.rand(2, 6, TOKEN_DIM) < 0.05).float()
    with torch.no_grad():
        want, got = ref(cond, mask, rows), q(cond, mask, rows)
        assert _rel(got, want) < 0.05
        cache, first = q.start_cache(cond, mask)
        stepped = [first] + [q.step_cache(cache, rows[:, t]) for t in range(rows.shape[1])]
    assert _rel(torch.stack(stepped, 1), got) < 0.05          # per-row input scales in a step: close, not equal
    assert isinstance(ref.blocks[0].step_weights().fc, StepLinear)   # the float32 model is untouched
