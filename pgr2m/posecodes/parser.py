"""The pose parser: joints → 70 bins → 392-code multi-hot (paper Sec. III-B, official code).

Two frame conventions:

* ``"body"`` (default) measures the joints as given (HumanML3D: the body faces +Z, its left at +X in the first
  frame), so every label of :func:`~pgr2m.posecodes.tables.code_names` is true of the body.
* ``"official"`` reproduces the official PGR²M/CoMo parser, which turns every frame 180° about Y (x → −x,
  z → −z) before measuring. That negates the relX and relZ values (categories 22–27 and 44–52) and nothing
  else, so official bin b of those categories equals body bin 2 − b (exactly, except for a value lying exactly
  on ±0.15 m); all other bins are identical. Use it with official code files and checkpoints.

The parser works at the input frame rate (20 fps for HumanML3D); models take every 4th frame
(:data:`MODEL_STRIDE`, official code).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.posecodes.binning import bin_values, bins_to_multihot, kind_slices
from pgr2m.posecodes.measure import MeasureConfig, measure
from pgr2m.posecodes.tables import NUM_CATEGORIES, NUM_CODES, KindName, check_convention

__all__ = ["PoseCodes", "parse", "convert_bins", "MODEL_STRIDE", "PARSER_FPS", "MIRRORED_CATEGORIES"]

MODEL_STRIDE = 4  # pose-code frames are every 4th parsed frame: unit_length = 2^down_t, down_t = 2 (official code)
PARSER_FPS = 20.0  # HumanML3D's frame rate, at which the official codes are computed (official code)

# categories whose bins the official 180° turn mirrors (b ↔ 2 − b): relX 22–27 and relZ 44–52
MIRRORED_CATEGORIES: tuple[int, ...] = tuple(
    i for kind, sl in kind_slices() if kind in (KindName.REL_X, KindName.REL_Z)
    for i in range(sl.start, sl.stop)
)


class PoseCodes(NamedTuple):
    """The parse of (..., T) frames.

    ``multihot`` bool (..., T, 392), exactly one active code per category; ``bins`` int64 (..., T, 70);
    ``values`` float (..., T, 70) the raw measurements in the chosen convention, before any jitter
    (degrees for angle/relV, metres for the rest).
    """

    multihot: torch.Tensor
    bins: torch.Tensor
    values: torch.Tensor


def _as_joints(joints: torch.Tensor | np.ndarray) -> torch.Tensor:
    if isinstance(joints, np.ndarray):
        if not np.issubdtype(joints.dtype, np.number):
            raise InputError(f"joints must be a numeric array; got dtype {joints.dtype}")
        joints = torch.from_numpy(np.ascontiguousarray(joints))
    elif not isinstance(joints, torch.Tensor):
        raise InputError(f"joints must be a torch tensor or a numpy array; got {type(joints).__name__}")
    if joints.ndim < 3 or joints.shape[-2:] != (22, 3):
        raise InputError(f"joints must have shape (..., T, 22, 3) (HumanML3D T2M joints, metres, Y up); got "
                         f"{tuple(joints.shape)}")
    if joints.dtype != torch.float64:
        joints = joints.to(torch.float32)  # the official parser computes in float32 (official code)
    if not torch.isfinite(joints).all():
        raise InputError("joints contain NaN or inf values")
    return joints


_DEFAULT = MeasureConfig()


def parse(joints: torch.Tensor | np.ndarray, convention: str = "body",
          generator: torch.Generator | None = None, config: MeasureConfig = _DEFAULT) -> PoseCodes:
    """Parse joints (..., T, 22, 3) in metres, Y up, T2M order, into pose codes.

    Computed in float32 (float64 inputs stay float64), on the input's device. Deterministic unless
    ``generator`` is given: then the official uniform jitter (±5° / ±0.05 m) is added to each value before
    binning, reproducibly for a given generator state. ``convention`` is ``"body"`` or ``"official"``: the
    official relX/relZ bins (categories 22–27, 44–52) are 2 − the body bins and their values the negated body
    values; every other category is identical (module docstring; :func:`convert_bins` maps one to the other).
    """
    check_convention(convention)
    joints = _as_joints(joints)
    lead = joints.shape[:-2]  # (..., T)
    values = measure(joints.reshape(-1, 22, 3), config)  # (N, 70), N = prod(..., T)
    if convention == "official":
        values[:, list(MIRRORED_CATEGORIES)] *= -1.0  # the 180° turn negates x and z offsets, exactly
    bins = bin_values(values, generator)
    return PoseCodes(bins_to_multihot(bins).reshape(lead + (NUM_CODES,)),
                     bins.reshape(lead + (NUM_CATEGORIES,)), values.reshape(lead + (NUM_CATEGORIES,)))


def convert_bins(bins: torch.Tensor, source: str, target: str) -> torch.Tensor:
    """Bins (..., 70) of one convention → the other: relX/relZ bins b → 2 − b, others kept (a new tensor)."""
    check_convention(source)
    check_convention(target)
    out = torch.as_tensor(bins).clone()
    if source != target:
        idx = list(MIRRORED_CATEGORIES)
        out[..., idx] = 2 - out[..., idx]
    return out
