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

:func:`parse` returns torch tensors (the multi-hot rows the models read); :func:`parse_bins` is the same parse
for NumPy callers that need only bins and values (``pgr2m posecodes``, timelines) and never imports torch. Both
run one measurement and one binning (:mod:`.measure`, :mod:`.binning`) and give identical bins.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.posecodes.binning import bin_values, kind_slices
from pgr2m.posecodes.measure import MeasureConfig, measure
from pgr2m.posecodes.tables import NUM_CATEGORIES, NUM_CODES, KindName, check_convention

if TYPE_CHECKING:
    import torch

__all__ = ["PoseCodes", "PoseBins", "parse", "parse_bins", "convert_bins", "MODEL_STRIDE", "PARSER_FPS",
           "MIRRORED_CATEGORIES"]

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


class PoseBins(NamedTuple):
    """The NumPy parse of (..., T) frames: ``bins`` int64 (..., T, 70) and ``values`` (..., T, 70).

    The same bins and values as :class:`PoseCodes` (float32, or float64 for float64 joints); the multi-hot
    rows, when needed, are :func:`pgr2m.posecodes.multihot.bins_to_multihot` of the bins.
    """

    bins: np.ndarray
    values: np.ndarray


def _check_joints(shape: tuple[int, ...], finite: bool) -> None:
    if len(shape) < 3 or tuple(shape[-2:]) != (22, 3):
        raise InputError(f"joints must have shape (..., T, 22, 3) (HumanML3D T2M joints, metres, Y up); got "
                         f"{tuple(shape)}")
    if not finite:
        raise InputError("joints contain NaN or inf values")


def _as_array(joints: Any) -> np.ndarray:
    """Joints as a C-contiguous float32 array (float64 kept): the official parser computes in float32."""
    if type(joints).__module__.split(".")[0] == "torch":
        raise InputError("parse_bins takes a NumPy array; use parse() for torch tensors")
    a = np.asarray(joints)
    if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        raise InputError(f"joints must be a real numeric array; got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.float64 if a.dtype == np.float64 else np.float32)
    _check_joints(a.shape, bool(np.isfinite(a).all()))
    return a


def _as_tensor(joints: Any) -> torch.Tensor:
    import torch

    if isinstance(joints, np.ndarray):
        joints = torch.from_numpy(_as_array(joints))
    elif not isinstance(joints, torch.Tensor):
        raise InputError(f"joints must be a torch tensor or a numpy array; got {type(joints).__name__}")
    if joints.dtype != torch.float64:
        joints = joints.to(torch.float32)  # the official parser computes in float32 (official code)
    _check_joints(tuple(joints.shape), bool(torch.isfinite(joints).all()))
    return joints


_DEFAULT = MeasureConfig()


def _values(joints: Any, convention: str, config: MeasureConfig) -> Any:
    """(..., T, 22, 3) → (N, 70) values in the convention, N = prod(..., T)."""
    values = measure(joints.reshape(-1, 22, 3), config)  # (N, 70)
    if convention == "official":
        values[:, list(MIRRORED_CATEGORIES)] *= -1.0  # the 180° turn negates x and z offsets, exactly
    return values


def parse(joints: torch.Tensor | np.ndarray, convention: str = "body",
          generator: torch.Generator | None = None, config: MeasureConfig = _DEFAULT) -> PoseCodes:
    """Parse joints (..., T, 22, 3) in metres, Y up, T2M order, into pose codes (torch tensors).

    Computed in float32 (float64 inputs stay float64), on the input's device. Deterministic unless
    ``generator`` is given: then the official uniform jitter (±5° / ±0.05 m) is added to each value before
    binning, reproducibly for a given generator state. ``convention`` is ``"body"`` or ``"official"``: the
    official relX/relZ bins (categories 22–27, 44–52) are 2 − the body bins and their values the negated body
    values; every other category is identical (module docstring; :func:`convert_bins` maps one to the other).
    """
    import torch

    from pgr2m.posecodes.multihot import bins_to_multihot

    check_convention(convention)
    joints = _as_tensor(joints)
    lead = joints.shape[:-2]  # (..., T)
    if joints.device.type == "cpu":  # NumPy measures and bins CPU data faster, with the same bits
        values_np = _values(joints.detach().numpy(), convention, config)  # (N, 70)
        values = torch.from_numpy(values_np)
        bins = bin_values(values, generator) if generator is not None else torch.from_numpy(bin_values(values_np))
    else:
        values = _values(joints, convention, config)  # (N, 70)
        bins = bin_values(values, generator)
    return PoseCodes(bins_to_multihot(bins).reshape(lead + (NUM_CODES,)),
                     bins.reshape(lead + (NUM_CATEGORIES,)), values.reshape(lead + (NUM_CATEGORIES,)))


def parse_bins(joints: np.ndarray, convention: str = "body", config: MeasureConfig = _DEFAULT) -> PoseBins:
    """Parse joints (..., T, 22, 3) like :func:`parse` (no jitter), with NumPy: bins and values as arrays."""
    check_convention(convention)
    joints = _as_array(joints)
    lead = joints.shape[:-2]  # (..., T)
    values = _values(joints, convention, config)  # (N, 70)
    return PoseBins(bin_values(values).reshape(lead + (NUM_CATEGORIES,)), values.reshape(lead + (NUM_CATEGORIES,)))


def convert_bins(bins: Any, source: str, target: str) -> Any:
    """Bins (..., 70) of one convention → the other: relX/relZ bins b → 2 − b, others kept.

    A new array of the input's kind: a NumPy array for a NumPy array, else a tensor.
    """
    check_convention(source)
    check_convention(target)
    if isinstance(bins, np.ndarray):
        out = bins.copy()
    else:
        import torch

        out = torch.as_tensor(bins).clone()
    if source != target:
        idx = list(MIRRORED_CATEGORIES)
        out[..., idx] = 2 - out[..., idx]
    return out
