"""The pose codes of a motion at model frames, as a readable document (``pgr2m posecodes --out codes.json``).

:func:`model_frame_codes` parses every 4th frame (:data:`MODEL_STRIDE`) of 20 fps joints and names the active
code of each category; :func:`codes_document` / :func:`document_json` write them as JSON with one key per line and
one frame per line (small, diff-friendly, deterministic). The CLI and the demo share this format.
"""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np

from pgr2m.posecodes.parser import MODEL_STRIDE, PARSER_FPS, PoseBins, parse_bins
from pgr2m.posecodes.tables import CATEGORIES, category_names, code_names

__all__ = ["ModelFrameCodes", "model_frame_codes", "codes_document", "document_json"]


class ModelFrameCodes(NamedTuple):
    """The pose codes of the model's frames (every 4th source frame) with their names and ids."""

    frames: list[int]  # source frame numbers (20 fps) of the T′ pose-code frames
    codes: PoseBins  # parse_bins() of those frames: bins (T′, 70) and values (T′, 70), NumPy
    code_ids: list[list[int]]  # (T′, 70) active code id per category
    names: list[list[str]]  # (T′, 70) their names in the chosen convention
    convention: str


def model_frame_codes(positions: np.ndarray, convention: str = "body", start: int = 0,
                      stop: int | None = None) -> ModelFrameCodes:
    """Parse frames start, start + 4, … < stop of joints (T, 22, 3) sampled at 20 fps (NumPy, no torch)."""
    stop = positions.shape[0] if stop is None else stop
    frames = list(range(start, stop, MODEL_STRIDE))
    codes = parse_bins(np.asarray(positions)[frames], convention=convention)
    names = code_names(convention)
    starts = [c.code_start for c in CATEGORIES]
    ids = [[s + b for s, b in zip(starts, row, strict=True)] for row in codes.bins.tolist()]
    return ModelFrameCodes(frames, codes, ids, [[names[i] for i in row] for row in ids], convention)


def codes_document(track: ModelFrameCodes, source: str) -> dict:
    """Build the JSON document of a clip's pose codes: conventions, frames, names, bins and code ids."""
    return {
        "source": source,
        "convention": track.convention,
        "fps": PARSER_FPS,
        "stride": MODEL_STRIDE,
        "frames": track.frames,
        "category_names": category_names(),
        "codes": track.names,
        "bins": track.codes.bins.tolist(),
        "code_ids": track.code_ids,
    }


def document_json(doc: dict) -> str:
    """Write ``doc`` as JSON text with one line per row of each nested list (readable, still plain JSON)."""
    lines = ["{"]
    items = list(doc.items())
    for k, (key, value) in enumerate(items):
        end = "," if k < len(items) - 1 else ""
        if isinstance(value, list) and value and isinstance(value[0], list):
            rows = [f"    {json.dumps(row, ensure_ascii=False)}" for row in value]
            lines.append(f"  {json.dumps(key)}: [\n" + ",\n".join(rows) + f"\n  ]{end}")
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value, ensure_ascii=False)}{end}")
    lines.append("}")
    return "\n".join(lines) + "\n"
