"""dense_linear: F.linear for inference; wide Linears through oneDNN, rows independent of the batch and threads."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

import pgr2m.model.blocks as blocks
from pgr2m.model.blocks import WIDE_LINEAR, dense_linear

needs_onednn = pytest.mark.skipif(blocks._ONEDNN is None, reason="this torch has no oneDNN (MKL-DNN) linear")


def _wide(out: int = 640, inp: int = WIDE_LINEAR, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(out, inp, generator=g) / inp ** 0.5, torch.randn(out, generator=g)


@needs_onednn
def test_a_wide_linear_is_f_linear_to_float_rounding_in_any_shape():
    w, b = _wide()
    g = torch.Generator().manual_seed(1)
    for shape in [(1, WIDE_LINEAR), (7, WIDE_LINEAR), (3, 5, WIDE_LINEAR), (2, 1, WIDE_LINEAR)]:
        x = torch.randn(*shape, generator=g)
        with torch.no_grad():
            y, y0 = dense_linear(x, w, b), dense_linear(x, w)
        assert y.shape == (*shape[:-1], w.shape[0]) and y.dtype == torch.float32
        torch.testing.assert_close(y, F.linear(x, w, b), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(y0, F.linear(x, w), rtol=1e-5, atol=1e-5)


@needs_onednn
def test_a_row_is_the_same_whatever_it_is_multiplied_with_and_on_any_thread_count():
    w, b = _wide(out=1024, inp=1024)
    x = torch.randn(70, 1024, generator=torch.Generator().manual_seed(2))
    before = torch.get_num_threads()
    try:
        with torch.no_grad():
            torch.set_num_threads(1)
            all_rows = dense_linear(x, w, b)
            for m in (1, 2, 3, 4, 5, 17, 69):
                assert torch.equal(dense_linear(x[:m], w, b), all_rows[:m]), m
            assert torch.equal(dense_linear(x[5:6], w, b)[0], all_rows[5])
            torch.set_num_threads(2)
            assert torch.equal(dense_linear(x, w, b), all_rows)
    finally:
        torch.set_num_threads(before)


def test_narrow_linears_training_and_other_dtypes_keep_f_linear_exactly():
    g = torch.Generator().manual_seed(3)
    narrow = torch.randn(1024, 256, generator=g)                # the built-in small model's MLP: in 256
    x = torch.randn(9, 256, generator=g)
    with torch.no_grad():
        assert torch.equal(dense_linear(x, narrow), F.linear(x, narrow))
    w, b = _wide()
    xw = torch.randn(9, WIDE_LINEAR, generator=g, requires_grad=True)
    y = dense_linear(xw, w, b)                                   # autograd on: F.linear, differentiable
    assert torch.equal(y, F.linear(xw, w, b)) and y.requires_grad
    with torch.no_grad():
        xd, wd = xw.detach().double(), w.double()
        assert torch.equal(dense_linear(xd, wd), F.linear(xd, wd))
