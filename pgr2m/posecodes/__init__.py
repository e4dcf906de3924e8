"""The pose parser (paper Sec. III-B): 70 pose categories, 392 pose codes.

Contents:

* :mod:`.tables` — the typed rules: 7 kinds (thresholds, noise, bin labels), 70 categories (joints, our names,
  the official codebook labels with the 31–33 fix noted), code names;
* :mod:`.measure` — the 27-joint array and the 70 raw measurements, one algorithm for NumPy and torch;
* :mod:`.binning` — deterministic binning (jitter only with a ``torch.Generator``);
* :mod:`.multihot` — the models' layout: bins ↔ multi-hot (torch);
* :mod:`.parser` — :func:`parse` joints → :class:`PoseCodes` (torch), :func:`parse_bins` → :class:`PoseBins`
  (NumPy, same bins), the "body" and "official" conventions;
* :mod:`.editing` — "left elbow: straight" specs and span edits of the bins (the inverse path for editing);
* :mod:`.document` — the codes at model frames as a JSON document (what ``pgr2m posecodes --out x.json`` writes);
* :mod:`.timeline` — a categories × time picture (matplotlib, optional).

Only :mod:`.multihot` needs torch at import, and it loads on first use of its names: the parser, documents and
timelines of NumPy joints run without torch (``pgr2m posecodes``).
"""

from typing import Any

from pgr2m.posecodes.document import ModelFrameCodes, codes_document, document_json, model_frame_codes
from pgr2m.posecodes.editing import Edit, apply_edits, edit_multihot, parse_edit_spec
from pgr2m.posecodes.parser import (
    MIRRORED_CATEGORIES,
    MODEL_STRIDE,
    PARSER_FPS,
    PoseBins,
    PoseCodes,
    convert_bins,
    parse,
    parse_bins,
)
from pgr2m.posecodes.tables import (
    CATEGORIES,
    KINDS,
    NUM_CATEGORIES,
    NUM_CODES,
    AngleKind,
    Category,
    Kind,
    KindName,
    LengthKind,
    category_names,
    code_names,
    official_category_names,
    official_code_names,
)
from pgr2m.posecodes.timeline import TimelineConfig, draw_timeline

__all__ = [
    "parse", "PoseCodes", "parse_bins", "PoseBins", "convert_bins", "MODEL_STRIDE", "PARSER_FPS", "MIRRORED_CATEGORIES",
    "NUM_CODES", "NUM_CATEGORIES", "CATEGORIES", "KINDS", "Category", "Kind", "AngleKind", "LengthKind", "KindName",
    "code_names", "category_names", "official_code_names", "official_category_names",
    "bins_to_multihot", "multihot_to_bins",
    "ModelFrameCodes", "model_frame_codes", "codes_document", "document_json",
    "Edit", "parse_edit_spec", "apply_edits", "edit_multihot", "draw_timeline", "TimelineConfig",
]



def __getattr__(name: str) -> Any:
    """Load the torch-backed multi-hot layout on first use (keeps ``import pgr2m.posecodes`` torch-free)."""
    if name in ("bins_to_multihot", "multihot_to_bins"):
        from pgr2m.posecodes import multihot

        return getattr(multihot, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
