"""Locomotion moves: instructions about where and how fast the body travels ("turn left", "walk faster", "stop").

Every other editing rule keeps the root's path (:mod:`pgr2m.pipeline.pose_moves` moves limbs relative to the
root). A locomotion move changes the path itself from the span's first frame (where the moved body *is* the
source, so the first seam is continuous by construction), and the motion goes on from where the span left it:

* **turn** (side left / right, ``degrees``): the heading turns by ``degrees`` (towards the character's left
  = about +Y, its facing +Z turning to +X) with an eased rate over the first half of the span, then holds. The
  source's own travel, frame by frame, is turned with the heading, and so is the body about the root. After
  the span the source goes on turned by the whole turn along the new path: its frames moved rigidly (turned
  about +Y and shifted), each pose the source's;
* **pace** (``factor`` = the speed multiplier; 0 = stop): the motion is re-timed. Over the span it replays the
  source at ``factor`` times its rate, poses and path (linearly interpolated between source frames), the rate
  eased from 1 over the span's first :data:`PACE_EASE_SECONDS` and back to 1 over its last where source frames
  follow: a faster walk takes faster steps along the source's own path, a stop slows to a standstill, holds,
  and walks on. After the span the motion is the source's own frames from the one the replay reached (the
  held rate is rounded so that it reaches a whole frame: 1.5 × over 31 frames is 1.48 ×), so the path and
  the steps go on unbroken. A faster replay that runs past the source's last frame holds it (``short_by``
  says by how much: :func:`pgr2m.pipeline.edit.edit` first makes the source longer, by the model for a source it
  made, otherwise from the source's own frames, :mod:`pgr2m.pipeline.continuation`); a slower one
  leaves the source's last frames past the motion's end. The frame count stays the source's; the notes say
  what was held or left out.

Before the span the motion stays the source exactly. A turn or a pace never slides the body back to where the
source would have been (the feet would skate to get there): the frames after the span follow the edited path.

Conventions: T2M joints (T, 22, 3), metres, Y up. Shapes: T frames, n = b − a span frames.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.motion import positions_at
from pgr2m.pipeline.pose_moves import PoseMove

__all__ = ["LOCOMOTION_MOVES", "Carried", "is_locomotion", "locomote", "locomotion_quantity", "heading_deg",
           "heading_rad", "turn_y", "TURN_DEG", "FASTER", "SLOWER", "PACE_EASE_SECONDS"]

LOCOMOTION_MOVES = ("turn", "pace")
#: "turn left": a quarter turn ("slightly" halves it, "more" doubles it: about-face)
TURN_DEG = 90.0
#: "walk faster" → 1.5 × the source's rate ("much" 2 ×, "slightly" 1.25 ×); "walk slower" → 1 / (1 + that)
FASTER = 0.5
SLOWER = 1.0
#: a pace change eases in (and, where source frames follow the span, back out) over this long, as a walker
#: speeds up or slows down over a step or so rather than at once (an even number of frames: see ``_pace``)
PACE_EASE_SECONDS = 0.3


class Carried(NamedTuple):
    """A locomotion move made: the whole motion, and how the frames after the span carry on.

    ``joints`` (T, 22, 3) float64: the source before the span, the move over it, the source carried on after it.
    ``factor``: the pace made where the span is held (a pace's rounded rate; 1 for a turn). ``tail_from``: the
    source frame the span's stop frame shows (a pace with frames after the span; None otherwise).
    ``turned_deg``: the heading change the frames after the span keep (a turn; 0 otherwise). ``held_from``: the
    first frame that holds the source's last frame (a faster pace that runs past it; None otherwise), and
    ``short_by`` how many more source frames the replay would have needed. ``times`` (T,) float64: the source
    frame each frame shows, fractional where the replay falls between two (a pace; None: each its own, a turn)."""

    joints: np.ndarray
    notes: list[str]
    factor: float = 1.0
    tail_from: int | None = None
    turned_deg: float = 0.0
    held_from: int | None = None
    short_by: int = 0
    times: np.ndarray | None = None

    def after(self, stop: int, num_frames: int, more: tuple[int, str] | None = None) -> str:
        """Say what the frames after the span are ("" when the span ends the motion).

        ``more``: where the joints were a longer motion (the source gone on past its end,
        :mod:`pgr2m.pipeline.continuation`), the source's own frame count and what its frames past that are
        (e.g. "the model's continuation of it")."""
        if stop >= num_frames:
            return ""
        own = num_frames if more is None else more[0]
        if self.tail_from is not None:
            first = min(self.tail_from, own - 1)
            last = min(self.tail_from + num_frames - stop, own)
            extra = self.tail_from + num_frames - stop - last
            rest = ("" if extra <= 0 else ", then its last frame held" if more is None else
                    f", then {extra} frames of {more[1]}")
            return (f"frames {stop}:{num_frames} are the source's frames {first}:{last}{rest}"
                    + (" (after the stop)" if self.factor == 0 else f" (the span replayed at {self.factor:.3g}×)"))
        return (f"frames {stop}:{num_frames} are the source's, turned {abs(self.turned_deg):.3g}° "
                f"{'left' if self.turned_deg > 0 else 'right'} along the new path")


def is_locomotion(move: PoseMove) -> bool:
    """Whether ``move`` changes the root's path (a turn or a pace) rather than the pose."""
    return move.kind in LOCOMOTION_MOVES


def turn_y(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Vectors v (n, …, 3) turned about +Y by phi (n,) radians (+Z towards +X for phi > 0)."""
    c = np.cos(phi).reshape((-1,) + (1,) * (v.ndim - 2))
    s = np.sin(phi).reshape((-1,) + (1,) * (v.ndim - 2))
    out = v.copy()
    out[..., 0] = v[..., 0] * c + v[..., 2] * s
    out[..., 2] = -v[..., 0] * s + v[..., 2] * c
    return out


def _ease(x: np.ndarray) -> np.ndarray:
    return x * x * (3.0 - 2.0 * x)


def _pace(j: np.ndarray, start: int, stop: int, factor: float, ease: int, t: int) -> Carried:
    """Re-time ``j`` (≥ t, 22, 3) from ``start``: ``factor`` × its rate over [start, stop), eased, then 1 again.

    The result has ``t`` frames; the replay may use all of ``j``'s frames (a source continued past its end).

    Each step k of the span (frame start + k → start + k + 1) advances the source's time by
    r_k = 1 + (factor − 1)·w_k, w_k rising 0 → 1 over ``ease`` steps (sampled at step midpoints, a smoothstep:
    the ramp sums to exactly ease / 2) and falling back where the span has frames after it. The held rate is
    then rounded so that the time at ``stop`` is a whole frame, whose source frames follow one for one."""
    last, n = j.shape[0] - 1, stop - start
    tail = stop < t
    half = ease // 2 * 2                                        # even: the ramps sum to whole frames
    e_in = min(half, (n // 2 if tail else n) // 2 * 2) if start > 0 else 0
    e_out = min(half, n // 2 // 2 * 2) if tail else 0
    w = np.ones(n)
    if e_in:
        w[:e_in] = _ease((np.arange(e_in) + 0.5) / e_in)
    if e_out:
        w[n - e_out:] = _ease((e_out - np.arange(e_out) - 0.5) / e_out)
    notes: list[str] = []
    made, tail_from = float(factor), None
    if tail:
        total = int(round(w.sum()))                             # n − (e_in + e_out) / 2, exactly
        extra = int(round((factor - 1.0) * total))
        made = 1.0 + extra / total if total else 1.0
        tail_from = start + n + extra
    rate = 1.0 + (made - 1.0) * w                                # (n,) source frames per frame
    times = np.concatenate([[float(start)], start + np.cumsum(rate)[:-1]])              # frames start … stop − 1
    if tail:
        times = np.concatenate([times, tail_from + np.arange(t - stop, dtype=np.float64)])
    out = j[:t].copy()
    out[start:] = positions_at(j, np.minimum(times, last))
    if tail:                                                    # the tail's times are whole: the source's frames
        held = np.clip(np.arange(tail_from, tail_from + t - stop), 0, last)
        out[stop:] = j[held]
    over = times > last
    held_from = start + int(np.argmax(over)) if over.any() else None
    short_by = int(np.ceil(times.max() - last - 1e-9)) if over.any() else 0
    if held_from is not None:
        notes.append(f"at {made:.3g}× the motion runs past the source's last frame from frame {held_from}; it "
                     "holds that frame (give a longer source motion to keep walking)")
    if tail and tail_from + (t - stop) <= last:
        notes.append(f"at {made:.3g}× the source's last {last + 1 - tail_from - (t - stop)} frames fall past the "
                     "motion's end")
    shown = np.arange(t, dtype=np.float64)
    shown[start:] = np.minimum(times, last)
    return Carried(out, notes, made, tail_from, 0.0, held_from, short_by, shown)


def locomote(joints: np.ndarray, start: int, stop: int, move: PoseMove, ease: int = 0,
             frames: int | None = None) -> Carried:
    """Make ``move`` from frame ``start`` of ``joints`` (T, 22, 3) over the span [start, stop), carried on after.

    ``ease``: the frames a pace eases in and out over (module docstring). ``frames``: the result's frame count
    (default T); ``joints`` may run longer — a source continued past its end — and a pace replays into those
    frames. Returns the whole motion (``frames``, 22, 3) float64 with how the frames after the span carry on
    (:class:`Carried`)."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise InputError(f"locomotion moves need T2M joints (T, 22, 3); got shape {j.shape}")
    t, n = (j.shape[0] if frames is None else int(frames)), stop - start
    if not 0 <= start < stop <= t <= j.shape[0]:
        raise InputError(f"frames {start}:{stop} are not a span inside the motion's {t} frames")
    if move.kind == "turn":
        if move.side not in ("left", "right"):
            raise InputError(f"a turn needs side left or right; got {move.side!r}")
        sign = 1.0 if move.side == "left" else -1.0
        over = max((n - 1) // 2, 1)
        phi = sign * np.radians(move.degrees) * _ease(np.clip(np.arange(t - start) / over, 0.0, 1.0))  # (T − a,)
        rest = j[start:t]
        root = rest[:, 0]
        steps = np.diff(root, axis=0) * np.array([1.0, 0.0, 1.0])                                 # (T − a − 1, 3)
        path = np.concatenate([root[:1], root[:1] + np.cumsum(turn_y(steps, phi[1:]), axis=0)])
        path[:, 1] = root[:, 1]
        out = j[:t].copy()
        out[start:] = turn_y(rest - root[:, None], phi) + path[:, None]
        return Carried(out, [], 1.0, None, float(np.degrees(phi[min(n, t - start) - 1])) if stop < t else 0.0)
    if move.kind == "pace":
        return _pace(j, start, stop, float(move.factor), ease, t)
    raise InputError(f"locomotion move {move.kind!r} is unknown; expected one of {list(LOCOMOTION_MOVES)}")


def heading_rad(j: np.ndarray) -> np.ndarray:
    """(n,) the facing direction of T2M joints (n, 22, 3) about +Y in radians (0 = +Z, π/2 = +X), in (−π, π]."""
    across = (j[:, 1] - j[:, 2]) + (j[:, 16] - j[:, 17])            # right → left, hips + shoulders
    return np.arctan2(-across[:, 2], across[:, 0])                  # forward = (−across_z, across_x)


def heading_deg(j: np.ndarray) -> np.ndarray:
    """(n,) the facing direction about +Y in degrees (0 = +Z, 90 = +X), unwrapped over the frames."""
    return np.degrees(np.unwrap(heading_rad(j)))


def locomotion_quantity(move: PoseMove) -> tuple[str, str, Callable[[np.ndarray, np.ndarray], float]]:
    """Return what a locomotion move changes: (what, unit, f(joints, reference) → one number), joints (n, 22, 3).

    That is a turn's mean heading relative to ``reference`` (the source, wrapped to ±180°), a pace's root
    travel (path length along the floor over the frames)."""
    if move.kind == "turn":
        def turned(x: np.ndarray, ref: np.ndarray) -> float:
            d = heading_deg(x) - heading_deg(ref)
            return float(((d + 180.0) % 360.0 - 180.0).mean())
        return "heading turned from the source's", "deg", turned
    if move.kind == "pace":
        def travel(x: np.ndarray, ref: np.ndarray) -> float:
            return float(np.linalg.norm(np.diff(x[:, 0], axis=0)[:, [0, 2]], axis=-1).sum())
        return "root travel", "m", travel
    raise KeyError(move.kind)
