"""An edit's locomotion moves carried past their span: the motion goes on from where the span left it.

A locomotion move ("turn left", "walk faster", "stop": :mod:`pgr2m.pipeline.locomotion`) changes where the body
goes, so the frames after its span are the source carried on from there — its own poses, turned and moved rigidly,
or re-timed by a pace — not the source as it was. A faster pace can run past the source's last frame: the model
continues a motion it made (:func:`~pgr2m.pipeline.continuation.continue_motion`) and any other goes on from its
own frames (:func:`~pgr2m.pipeline.continuation.loop_motion`), else the replay holds the last frame and says why.
:func:`carry_on` makes the moves in order (a second carries on the first's result) and keeps which source frame
each frame shows (``shown``: NaN where the model's new frames show none), which the edit records as
``source_time``.

Shapes: T frames, n = b − a span frames, J = 22 joints.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.motion import Motion, frames_around
from pgr2m.pipeline.locomotion import PACE_EASE_SECONDS, locomote
from pgr2m.pipeline.pose_moves import PoseMove
from pgr2m.pipeline.text_to_motion import BACKENDS, TextToMotionModel

__all__ = ["CarriedOn", "carry_on", "pace_ease"]

log = logging.getLogger(__name__)


class CarriedOn(NamedTuple):
    """The motion after an edit's locomotion moves, and what they did."""

    joints: np.ndarray                                # (T, 22, 3) float64: the source, carried on past each span
    shown: np.ndarray                                 # (T,) the source frame each frame shows (NaN: none)
    targets: list[tuple[np.ndarray, int | None]]      # per move: its result over the span (n, 22, 3), held from
    paces: list[float]                                # per move: its pace factor
    after_span: list[str]                             # per move: what the frames after its span are
    notes: list[str]                                  # what to say, in order


def carry_on(src: Motion, a: int, b: int, loco: Sequence[PoseMove], model: TextToMotionModel,
             perm: list[int] | None, seed: int, cleanup: bool) -> CarriedOn:
    """Make the locomotion moves ``loco`` over [a, b) of ``src`` (T2M joints), each carried on past the span.

    ``perm``: the T2M order of a source given in another (the model continues only its own); ``seed``: the
    model's continuation; ``cleanup``: a loop's new frames are cleaned up."""
    t, fps = src.num_frames, src.fps
    notes: list[str] = []
    full = src.positions.astype(np.float64)
    loco_targets, carried, paces, after_span = [], None, [], []
    shown = np.arange(t, dtype=np.float64)          # (T,) the source frame each frame of ``full`` shows
    for m in loco:                    # the motion from the span on: before it the source, after it carried on
        carried = locomote(full, a, b, m, pace_ease(fps), fps=fps)
        reached = np.arange(t, dtype=np.float64)    # the frames of ``full`` (or of it gone on) carried shows
        went_on = _went_on(src, full, model, carried, loco, perm, seed, cleanup) if carried.short_by else None
        if isinstance(went_on, str):  # it holds the last frame: say why it could not go on
            carried.notes.append(f"it could not go on from its own frames: {went_on}")
            went_on = None
        if went_on is not None:       # a faster pace that ran out of source: the replay goes on into more of it
            longer, how, more_is = went_on
            notes.append(f"the replay needed {carried.short_by} frames past the source's last: {how}")
            more = longer.positions[:t + carried.short_by].astype(np.float64)
            carried = locomote(more, a, b, m, pace_ease(fps), frames=t, fps=fps)
            loop_from = longer.metadata["continued"].get("loop_from")
            reached = np.arange(more.shape[0], dtype=np.float64)
            if loop_from is None:                    # the model's new frames show no frame of the source
                reached[t:] = np.nan
            else:
                from pgr2m.pipeline.continuation import looped_time

                reached = looped_time(reached, t, int(loop_from))
        full = carried.joints
        shown = _shown(shown, None if carried.times is None else _shown(reached, carried.times))
        paces.append(carried.factor)
        loco_targets.append((full[a:b], carried.held_from))
        notes += carried.notes
        # (a second move carries on the first's result)
        after_span.append(carried.after(b, t, None if went_on is None else (t, more_is)))
    return CarriedOn(full, shown, loco_targets, paces, after_span, notes)


def _went_on(src: Motion, joints: np.ndarray, model: TextToMotionModel, carried, loco, perm, seed: int,
             cleanup: bool) -> tuple[Motion, str, str] | str:
    """Continue the motion for a pace that ran past its end: the motion, longer, how, and what its new frames are.

    ``joints`` (T, 22, 3): the motion as the moves before this one left it. The model continues a motion it made
    (its ``backend``), at its rate, on the T2M joints in T2M order, with one locomotion move asked (a pace after
    a turn would continue the turned motion); any other goes on from its own frames
    (:func:`~pgr2m.pipeline.continuation.loop_motion`, a walk's steps again). Where neither can, why not: the
    replay holds the last frame, as its note says."""
    from pgr2m.pipeline.continuation import continue_motion, loop_motion

    need = carried.short_by + 1
    if (len(loco) == 1 and perm is None and str(src.metadata.get("backend", "")) in BACKENDS
            and abs(src.fps - model.fps) <= 1e-6 and model.base is not None):
        try:
            longer = continue_motion(src, model, need, seed=seed)
            return longer, f"the model continued the source (its own caption, seed {seed})", \
                "the model's continuation of it"
        except InputError as exc:              # too much to continue: its own frames, else the last one held
            log.info("edit: the model could not continue the source: %s", exc)
    from pgr2m.cleanup import CleanupConfig

    try:
        longer = loop_motion(replace(src, positions=joints.astype(src.positions.dtype), rotations=None), need,
                             cleanup=CleanupConfig(measure=False) if cleanup else None)
    except InputError as exc:
        return str(exc)
    k = longer.metadata["continued"]["loop_from"]
    return longer, (f"the source went on from its own frames after frame {k} (the frame most like its last), "
                    "turned and moved on from there"), f"its own frames from {k + 1} on, again"


def _shown(before: np.ndarray, times: np.ndarray | None) -> np.ndarray:
    """Return (T,) the source frame each frame shows after a move that shows ``times`` (T,) of its input's frames.

    ``before`` (N,): the source frame each of that input's frames shows. Between two frames, the time between
    theirs (where the two are not neighbours in the source, a loop's junction: the nearer); NaN stays NaN.
    ``times`` None: the move kept every frame where it was."""
    if times is None:
        return before.copy()
    out = np.full(times.shape, np.nan)
    ok = np.isfinite(times)
    lo, hi, f = frames_around(times[ok], before.shape[0])
    a, b = before[lo], before[hi]
    mixed = a + (b - a) * f
    jump = np.abs(b - a) > 1.5
    mixed[jump] = np.where(f[jump] < 0.5, a[jump], b[jump])
    out[ok] = mixed
    return out


def pace_ease(fps: float) -> int:
    """Return the frames a pace change eases over at ``fps`` (even, at least 2)."""
    return max(2, int(round(PACE_EASE_SECONDS * fps / 2)) * 2)
