"""The report of an edit (:func:`pgr2m.pipeline.edit.edit`; docs/editing.md lists the fields).

It says where the edit was made, what stayed, how fast its seams are, what each change reached and where the
span's pose came from.

Speeds in m/s, lengths in metres, frames half-open at the source's own rate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pgr2m.pipeline.edit_effects import Effect

__all__ = ["EditReport"]


@dataclass(frozen=True)
class EditReport:
    """Frames [frame_start, frame_stop) of the source's ``num_frames`` at ``fps``; speeds in m/s."""

    frame_start: int
    frame_stop: int
    num_frames: int
    fps: float
    blend: int                     # transition frames inside the span at each seam
    max_outside_change_m: float    # largest joint change outside the span, world space, from the source there
    #                                (after a locomotion edit's span: the source carried on, ``after_span``; 0: exactly)
    seam_start_mps: float | None   # fastest joint across the first seam's transition (None: the span starts at 0)
    seam_stop_mps: float | None    # … the last seam's (None: the span ends the motion)
    source_peak_mps: float         # fastest joint anywhere in the source
    held_peak_mps: float           # fastest joint where the edit is held
    seams_ok: bool                 # no seam faster than the motion's own peak
    effects: tuple[Effect, ...]    # each asked change, measured where the edit is held
    token_start: int               # the pose-code frames PGR²M's codes were edited on (model frames / 4)
    token_stop: int
    pose_codes_changed: int        # (frame, category) pairs whose code changed
    residual_codes_changed: int    # (stage, frame) pairs re-predicted differently
    decoder_reached: tuple[float | None, ...]  # per effect: how far the decoded codes alone went (None: not known)
    notes: tuple[str, ...] = ()
    seam_limit_mps: float | None = None  # the fastest a seam may be: the source's peak (× a faster pace asked for)
    pose_from: str = "body"        # where the span's edited pose came from: "decoder" or "body" (pgr2m.pipeline.edit)
    decoder_pose_reached: float | None = None  # the least share of a target the decoder's change made on the
    #                                            source reached (None: not tried); "decoder" from REACH_GOAL up
    frame_sources: tuple[str, ...] = ()  # per span frame: "decoder" / "body" where held, "blend:<that>" on a ramp
    after_span: str = ""           # a locomotion edit's frames after the span: which source frames, how moved

    def summary(self) -> str:
        """Say in one line where the edit was made, its seams, where the pose came from and each change's effect."""
        seams = "/".join("–" if v is None else f"{v:.2f}" for v in (self.seam_start_mps, self.seam_stop_mps))
        outside = "outside the span" if not self.after_span else "outside the span, from the source carried on"
        head = (f"frames {self.frame_start}:{self.frame_stop} of {self.num_frames} at {self.fps:g} fps, blend "
                f"{self.blend}: max change {outside} {self.max_outside_change_m:.3g} m; seam speeds "
                f"{seams} m/s (source peak {self.source_peak_mps:.2f}){'' if self.seams_ok else ' FASTER'}")
        tried = ("" if self.decoder_pose_reached is None else
                 f", the decoder's change reached {100 * self.decoder_pose_reached:.0f} %")
        runs = _runs(self.frame_sources, self.frame_start)
        parts = ([head, f"pose from the {self.pose_from}{tried}: {runs}"] + [e.summary() for e in self.effects]
                 + ([f"after the span: {self.after_span}"] if self.after_span else []) + list(self.notes))
        return "; ".join(parts)

    def as_dict(self) -> dict[str, Any]:
        """Return the report as the JSON the edit's metadata and ``--json`` hold."""
        d = dataclasses.asdict(self)
        d["effects"] = [dataclasses.asdict(e) for e in self.effects]
        return d


def _runs(sources: Sequence[str], start: int) -> str:
    """Per-frame sources → "decoder 26:54, blend:decoder 20:26 …" (frame ranges, half-open)."""
    out, i = [], 0
    while i < len(sources):
        j = i
        while j < len(sources) and sources[j] == sources[i]:
            j += 1
        out.append(f"{sources[i]} {start + i}:{start + j}")
        i = j
    return ", ".join(out)
