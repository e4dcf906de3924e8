"""Editing pose codes: name a code in words, overwrite a category over a span of frames (paper Sec. III-H).

A spec is "<category>: <label>", e.g. ``"left elbow: straight"``, ``"left hand vs torso depth: in front"`` or
``"left hand to right hand distance: 0.3-0.4 m"``; matching ignores case and repeated spaces, and the label
may also be a bin number (``"left knee: 17"``). Names are those of :func:`~pgr2m.posecodes.tables.code_names`,
true of the body; with ``convention="official"`` the returned relX/relZ bin is the official one (2 − body
bin), so that it can be written into bins parsed with that convention.

An edit is (category, bin, start_frame, stop_frame) with the frames half-open, ``start <= f < stop``, in the
frames of the bins being edited (pose-code frames when they are model-rate codes). The notebook of the
official code overwrites whole spans in the same way (official code, step 5).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, NamedTuple

from pgr2m.errors import InputError
from pgr2m.posecodes.tables import (
    CATEGORIES,
    NUM_CATEGORIES,
    Category,
    category_of_code,
    check_convention,
    official_code_names,
)

if TYPE_CHECKING:
    import torch

__all__ = ["Edit", "parse_edit_spec", "apply_edits", "edit_multihot", "resolve_category", "resolve_bin"]


class Edit(NamedTuple):
    """Set ``category`` to ``bin`` on frames ``start <= f < stop``."""

    category: int
    bin: int
    start: int
    stop: int


def _norm(text: str) -> str:
    return re.sub(r"\s+", " ", text.strip().lower())


_BY_NAME = {_norm(c.name): c.index for c in CATEGORIES}


def resolve_category(category: int | str) -> int:
    """Resolve a category index or name (ours, any case) to its index; an InputError lists the valid names."""
    if isinstance(category, bool):
        raise InputError(f"category must be an index 0..{NUM_CATEGORIES - 1} or a name; got {category!r}")
    if isinstance(category, int):
        if 0 <= category < NUM_CATEGORIES:
            return category
        raise InputError(f"category index {category} is out of range; expected 0..{NUM_CATEGORIES - 1}")
    if isinstance(category, str):
        key = _norm(category)
        if key in _BY_NAME:
            return _BY_NAME[key]
        close = [c.name for c in CATEGORIES if key and (key in _norm(c.name) or _norm(c.name) in key)]
        hint = f"; did you mean: {', '.join(repr(n) for n in close[:6])}" if close else ""
        raise InputError(f"unknown pose category {category!r}{hint}. Valid categories: "
                         f"{', '.join(c.name for c in CATEGORIES)}")
    raise InputError(f"category must be an index or a name; got {type(category).__name__}")


def _labels(cat: Category) -> list[str]:
    return list(cat.spec.bin_labels)


def resolve_bin(category: int | str, label: int | str, convention: str = "body") -> int:
    """Resolve a bin label (ours, body-true) or bin number of ``category`` to its bin index in ``convention``."""
    check_convention(convention)
    cat = CATEGORIES[resolve_category(category)]
    labels = _labels(cat)
    if isinstance(label, str) and _norm(label).isdigit():
        label = int(_norm(label))
    if isinstance(label, bool) or not isinstance(label, (int, str)):
        raise InputError(f"bin label must be a name or a number; got {label!r}")
    if isinstance(label, int):
        if not 0 <= label < cat.num_bins:
            raise InputError(f"bin {label} is out of range for '{cat.name}'; expected 0..{cat.num_bins - 1} "
                             f"({', '.join(labels)})")
        return label  # a bare number is a bin index in the requested convention
    key = _norm(label)
    for b, lab in enumerate(labels):
        if _norm(lab) == key:
            if convention == "official" and cat.spec.mirrored_by_turn:
                return cat.num_bins - 1 - b
            return b
    raise InputError(f"unknown label {label!r} for '{cat.name}'; valid labels: {', '.join(labels)} "
                     f"(or a bin number 0..{cat.num_bins - 1})")


@functools.lru_cache(maxsize=1)
def _official_ids() -> dict[str, int]:
    return {_norm(n): i for i, n in enumerate(official_code_names(full=True))}


def parse_edit_spec(spec: str, convention: str = "body") -> tuple[int, int]:
    """"<category>: <label>" → (category index, bin index in ``convention``).

    The official codebook's full names (verbatim, e.g. "L-hand vs R-hand distance 1", as the official editing
    notebook's custom mode uses them) are accepted too; they name official code ids, so in the body convention
    their relX/relZ bins are mirrored. Their categories 31–33 are the mislabelled ones (tables docstring).
    """
    if isinstance(spec, str) and _norm(spec) in _official_ids():
        code = _official_ids()[_norm(spec)]
        cat = CATEGORIES[category_of_code(code)]
        b = code - cat.code_start
        if convention != "official" and cat.spec.mirrored_by_turn:
            b = cat.num_bins - 1 - b
        return cat.index, b
    if not isinstance(spec, str) or ":" not in spec:
        raise InputError(f"edit spec {spec!r} must look like '<category>: <label>', "
                         "e.g. 'left elbow: straight'")
    name, _, label = spec.rpartition(":")
    cat = resolve_category(name.strip())
    label = label.strip()
    return cat, resolve_bin(cat, label, convention)


def apply_edits(bins: torch.Tensor, edits: Iterable[Sequence], convention: str = "body") -> torch.Tensor:
    """bins int (T, 70) + edits [(category, bin, start_frame, stop_frame), …] → edited bins (a new tensor).

    ``category`` may be an index or a name, ``bin`` an index or a label (resolved in ``convention``); frames
    are half-open and must satisfy 0 <= start < stop <= T. Later edits overwrite earlier ones where they
    overlap.
    """
    import torch

    out = torch.as_tensor(bins)
    integer = not (out.dtype.is_floating_point or out.dtype.is_complex or out.dtype == torch.bool)
    if out.ndim != 2 or out.shape[1] != NUM_CATEGORIES or not integer:
        raise InputError(f"bins to edit must be integers of shape (T, {NUM_CATEGORIES}); got "
                         f"{out.dtype} {tuple(out.shape)}")
    out = out.to(torch.int64).clone()
    t = out.shape[0]
    for n, edit in enumerate(edits):
        if isinstance(edit, str) or len(edit) != 4:
            raise InputError(f"edit #{n} {edit!r} must be (category, bin, start_frame, stop_frame)")
        category, label, start, stop = edit
        cat = resolve_category(category)
        b = resolve_bin(cat, label, convention)
        if not all(isinstance(f, int) and not isinstance(f, bool) for f in (start, stop)):
            raise InputError(f"edit #{n}: frames must be integers; got start={start!r}, stop={stop!r}")
        if not 0 <= start < stop <= t:
            raise InputError(f"edit #{n} ({CATEGORIES[cat].name}): frames {start}:{stop} are out of range; "
                             f"expected 0 <= start < stop <= {t} (half-open, {t} frames)")
        out[start:stop, cat] = b
    return out


def edit_multihot(multihot: torch.Tensor, edits: Iterable[Sequence],
                  convention: str = "body") -> torch.Tensor:
    """multi-hot (T, 392) + edits → the edited multi-hot (T, 392) bool, still one code per category."""
    from pgr2m.posecodes.multihot import bins_to_multihot, multihot_to_bins

    return bins_to_multihot(apply_edits(multihot_to_bins(multihot), edits, convention))
