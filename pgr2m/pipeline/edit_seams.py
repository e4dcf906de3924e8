"""The seams of an edit: how fast its joints move across them, and the span's clean-up kept within that.

A seam is where an edited span meets the source frames beyond it (:mod:`.edit_span` blends the edit in there).
It passes when no joint moves faster across it than the motion's own fastest joint (times the pace a locomotion
edit asked for): :class:`SeamSpeeds`. :func:`clean_span` cleans the span up (feet, floor, jitter) with every
frame outside it kept as it is, fading over longer where the clean-up would make a seam faster.

Shapes: T frames, J joints. Positions in metres, speeds in m/s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pgr2m.motion import Motion

__all__ = ["joint_speeds", "SeamSpeeds", "seam_speeds", "clean_span"]


def joint_speeds(positions: np.ndarray, fps: float) -> np.ndarray:
    """(T − 1, J) joint speeds in m/s between consecutive frames."""
    return np.linalg.norm(np.diff(np.asarray(positions, dtype=np.float64), axis=0), axis=-1) * float(fps)


class SeamSpeeds(NamedTuple):
    """Seam speeds: the fastest joint (m/s) across each seam's transition, and the peaks to compare with.

    None where there is no seam on that side; the source's peak is over the whole motion, the edit's where it
    is held (weight 1).
    """

    start: float | None
    stop: float | None
    source_peak: float
    held_peak: float
    pace: float = 1.0              # an edit asked to move faster ("walk faster" 1.5) may be that much faster

    @property
    def worst(self) -> float:
        """The faster of the two seams (0 without seams)."""
        return max([v for v in (self.start, self.stop) if v is not None], default=0.0)

    @property
    def limit(self) -> float:
        """The fastest a seam may be: the source's fastest joint, times the pace asked for.

        An edit that is faster where it is held does not excuse a fast seam; a walk asked to go 1.5 × faster
        may be that much faster.
        """
        return self.source_peak * max(self.pace, 1.0)

    @property
    def ok(self) -> bool:
        """Whether no seam is faster than :attr:`limit`."""
        return self.worst <= self.limit + 1e-6


def seam_speeds(edited: np.ndarray, source: np.ndarray, weights: np.ndarray, start: int, stop: int,
                fps: float, pace: float = 1.0) -> SeamSpeeds:
    """Measure the seam speeds of ``edited`` (T, J, 3): over each transition and across its boundary."""
    v = joint_speeds(edited, fps).max(-1)                                  # (T − 1,) fastest joint
    t = edited.shape[0]
    ramp = (weights > 0) & (weights < 1)
    held = np.flatnonzero(weights >= 1)

    def over(frames: np.ndarray) -> float | None:
        if frames.size == 0:
            return None
        lo, hi = max(int(frames.min()) - 1, 0), min(int(frames.max()) + 1, t - 1)
        return float(v[lo:hi].max()) if hi > lo else None

    mid = (start + stop) / 2
    first = np.flatnonzero(ramp[:int(np.ceil(mid))]) if start > 0 else np.array([], dtype=int)
    last = np.flatnonzero(ramp)[np.flatnonzero(ramp) >= mid] if stop < t else np.array([], dtype=int)
    if start > 0 and first.size == 0:                                      # no ramp: the step itself
        first = np.array([start])
    if stop < t and last.size == 0:
        last = np.array([stop - 1])
    held_v = joint_speeds(edited[held], fps).max() if held.size > 1 and np.all(np.diff(held) == 1) else 0.0
    return SeamSpeeds(over(first), over(last), float(joint_speeds(source, fps).max()) if t > 1 else 0.0,
                      float(held_v), float(pace))


def clean_span(source: Motion, edited: np.ndarray, keep: np.ndarray, weights: np.ndarray, start: int, stop: int,
               pace: float, speeds: SeamSpeeds, generated: bool) -> tuple[np.ndarray, SeamSpeeds, list[str]]:
    """Clean the edited span up (feet, floor, jitter) with every ``keep`` frame left as it is.

    ``edited`` (T, J, 3) the edit laid into ``source``; ``speeds`` its seams before the clean-up. The clean-up
    fades into the kept frames over its blend; where that makes a seam faster than the edit left it and than the
    motion's peak, it fades over longer (doubling, up to half the span) and the best is kept. ``generated``: the
    source was made by the model, so its feet are held as ``generate`` holds them (one contact each); mocap's
    end where they step. Returns the positions, their seam speeds and what to say."""
    from dataclasses import replace

    from pgr2m.cleanup import CleanupConfig, cleanup_motion

    fps = source.fps
    split = False if generated else None
    best, was_ok = None, speeds.ok
    first = fade = CleanupConfig().blend_s
    while True:
        cleaned = cleanup_motion(replace(source, positions=edited, rotations=None),
                                 CleanupConfig(blend_s=fade, split_steps=split, own_foot_shape=split), keep=keep)
        s2 = seam_speeds(cleaned.motion.positions, source.positions, weights, start, stop, fps, pace)
        if best is None or s2.worst < best[1].worst:
            best = (cleaned.motion.positions, s2, fade, cleaned.report.note)
        fade *= 2
        if s2.ok or not was_ok or fade * fps > max((stop - start) // 2, 1):
            break
    out, got, fade, note = best
    said = [] if fade == first else [f"the span's clean-up faded in over {fade:g} s (not {first:g} s) to keep the "
                                     "seams within the motion's peak speed"]
    if note:                                  # what the clean-up let go or could not do: said, not dropped
        said.append(f"the span's clean-up: {note}")
    return out, got, said
