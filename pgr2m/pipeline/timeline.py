"""A shot's timeline: ``"0-4: a person walks forward; 4-7: a person waves"`` parsed into its segments.

Its own module, without torch, so that ``recipe check`` and ``generate --timeline`` refuse a malformed timeline
before any model is loaded (:mod:`pgr2m.pipeline.shots` makes the shot).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pgr2m.errors import InputError

__all__ = ["ShotSegment", "parse_timeline", "looks_like_timeline", "MAX_SHOT_SECONDS"]

_SEGMENT = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*-\s*(\d+(?:\.\d+)?)\s*(?:s\s*)?:\s*(.+?)\s*$", re.S)
#: "START-END:" inside a prompt: another segment after a comma or other sign instead of ';'
_INNER = re.compile(r"[,|/]\s*\d+(?:\.\d+)?\s*-\s*\d+(?:\.\d+)?\s*(?:s\s*)?:")
#: a shot is at most an hour long (as every motion the tool reads and writes: pgr2m.data.motion_io)
MAX_SHOT_SECONDS = 3600.0


@dataclass(frozen=True)
class ShotSegment:
    """One prompt over [start_s, end_s) seconds of the shot."""

    start_s: float
    end_s: float
    text: str


def parse_timeline(spec: str | list) -> list[ShotSegment]:
    """Parse a timeline ``"0-4: text; 4-7: text"`` into segments.

    Also ``;``/newline separated, or a list of ``{start, end, text}`` tables / of ``"A-B: text"`` strings.
    They must start at 0 and follow each other without gaps."""
    if isinstance(spec, str):
        parts = [p for p in re.split(r"[;\n]", spec) if p.strip()]
    else:
        parts = list(spec)
    if not parts:
        raise InputError("empty timeline; expected '0-4: a person walks forward; 4-7: a person bows'")
    segs: list[ShotSegment] = []
    for part in parts:
        if isinstance(part, dict):
            try:
                seg = ShotSegment(float(part["start"]), float(part["end"]), str(part["text"]).strip())
            except (KeyError, TypeError, ValueError):
                raise InputError(f"timeline entry {part!r}: expected {{start = 0, end = 4, text = \"...\"}}") from None
        else:
            m = _SEGMENT.match(str(part))
            if not m:
                raise InputError(f"timeline segment {str(part).strip()!r}: expected 'START-END: prompt' in seconds, "
                                 "e.g. '0-4: a person walks forward'")
            seg = ShotSegment(float(m.group(1)), float(m.group(2)), m.group(3).strip())
        if not seg.text:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g} has no prompt")
        inner = _INNER.search(seg.text)
        if inner:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g}: its prompt {seg.text!r} holds another "
                             f"segment ({inner.group(0)[1:].strip()!r}); segments are separated by ';'")
        if seg.end_s > MAX_SHOT_SECONDS:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g}: a shot is at most "
                             f"{MAX_SHOT_SECONDS:g} s (an hour) long")
        if not seg.end_s > seg.start_s:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g}: the end must be after the start")
        expect = segs[-1].end_s if segs else 0.0
        if abs(seg.start_s - expect) > 1e-6:
            raise InputError(f"timeline segment {seg.start_s:g}-{seg.end_s:g} should start at {expect:g} s "
                             "(segments start at 0 and follow each other without gaps or overlaps)")
        segs.append(seg)
    return segs


def looks_like_timeline(text: str) -> bool:
    """Return whether a prompt is a timeline (``"0-4: …"``), given where one prompt was expected."""
    return bool(_SEGMENT.match(text))
