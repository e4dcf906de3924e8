"""A standing foot stays where it stands through an edit's blends.

An edit is blended into the source over a few frames at each seam (:mod:`pgr2m.pipeline.edit_span`), the whole
body at one weight per frame. Where the edit moves a foot that the source is standing on — "feet apart" in
the middle of a walk's step — the foot went w of the way from its place to the edit's while w rose, and a
planted foot slid: 0.5–0.6 m/s through both blends of a walk's "feet apart" (an audit; the foot in the air
moves as it likes). So each leg gets its own weight (:func:`leg_weights`): constant while the source's foot
stands — the least weight of its stance (0 for a foot that landed before the span: it stays where it landed;
for the blend out, the weight it lifts off with), so the foot waits for its next step to move — and eased
between its stances while it is in the air. Where a stance does not cross a blend (the weight the same all
through it) nothing changes.

Only edits that place the feet (:data:`FOOT_PLACING`) are blended so: an edit of a leg's shape ("straighten the
right knee", ``--set "right knee: bent 110-120 deg"``) held at a standing foot's weight kept the knee bent (74 %
and 54 % of the way on the built-in model's walk, against 100 %), and the clean-up plants those feet.

Shapes: n span frames, 2 legs (left, right).
"""

from __future__ import annotations

import numpy as np

from pgr2m.cleanup.contacts import contact_runs

__all__ = ["STANCE_SHARE", "FOOT_PLACING", "leg_weights", "held_frames", "feet_stay"]

#: the pose moves that place the feet (pgr2m.pipeline.pose_moves), whose blends hold a standing foot
FOOT_PLACING = ("feet apart", "feet together", "foot up")
#: a foot stands (for this) where the source stands on it at least this much (locomotion's standing share)
STANCE_SHARE = 0.5
#: a leg's weight this close to 1 counts as there (a stance just touching a ramp holds the foot at 0.97)
LEGS_THERE = 0.05
#: ... and the legs' held frames measure an edit where they last this long (s), else the body's do
LEGS_HELD_S = 0.25


def _smoothstep(x: np.ndarray) -> np.ndarray:
    return x * x * (3.0 - 2.0 * x)


def leg_weights(w: np.ndarray, stance: np.ndarray, seam_before: bool, seam_after: bool) -> np.ndarray:
    """Each leg's blend weight (n, 2) for the span's weights ``w`` (n,) and the source's ``stance`` (n, 2) bool.

    A stance that reaches the span's first (last) frame goes on before (after) it where there is a seam there,
    where the weight is 0. Between stances, and from the span's seams, the leg's difference from the body's
    weight is eased from one end's to the other's; beyond the last stance it is held (no seam) or eased to 0."""
    n = w.shape[0]
    out = np.repeat(w[:, None], 2, axis=1).astype(np.float64)
    for f in range(2):
        # anchors: frame → the leg's difference from the body's weight there (−1 and n: the seams, where w is 0)
        d = np.full(n, np.nan)
        for r0, r1 in contact_runs(stance[:, f]):
            ws = list(w[r0:r1])
            if (r0 == 0 and seam_before) or (r1 == n and seam_after):
                ws.append(0.0)
            c = min(ws)
            d[r0:r1] = c - w[r0:r1] if max(ws) - c > 1e-9 else 0.0
        if not np.any(d[~np.isnan(d)] != 0.0):
            continue                                           # no stance crosses a blend: the body's weight
        known = np.flatnonzero(~np.isnan(d))
        xs, ys = list(known), list(d[known])
        if seam_before:
            xs, ys = [-1, *xs], [0.0, *ys]
        if seam_after:
            xs, ys = [*xs, n], [*ys, 0.0]
        xs, ys = np.array(xs), np.array(ys)
        for i in np.flatnonzero(np.isnan(d)):                  # in the air: eased between the stances around it
            k = int(np.searchsorted(xs, i))
            if k == 0:
                d[i] = ys[0]
            elif k == len(xs):
                d[i] = ys[-1]
            else:
                x0, x1 = xs[k - 1], xs[k]
                d[i] = ys[k - 1] + (ys[k] - ys[k - 1]) * _smoothstep(np.array((i - x0) / (x1 - x0)))
        out[:, f] = np.clip(w + d, 0.0, 1.0)
    return out


def held_frames(weights: np.ndarray, legs: np.ndarray, fps: float) -> np.ndarray:
    """Return the frames where the edit is held: the body's weight and each leg's are 1.

    A standing foot moves at its next step; where that leaves less than :data:`LEGS_HELD_S` (a short span
    against the steps: the feet are both there for a moment between them), where the body's weight is 1, or at
    its fullest."""
    body = np.flatnonzero(weights >= 1.0)
    both = np.flatnonzero((weights >= 1.0) & (legs.min(axis=1) >= 1.0 - LEGS_THERE))
    if both.size >= max(LEGS_HELD_S * fps, 1.0):
        return both
    return body if body.size else np.flatnonzero(weights == weights.max())


#: a standing foot may move this much faster than the source's own standing feet (m/s) and still stand …
STANDING_SLACK_MPS = 0.05
#: … where the source's is slower than this (m/s)
STILL_MPS = 0.1


def feet_stay(source: np.ndarray, edited: np.ndarray, start: int, stop: int, fps: float) -> bool:
    """Whether ``edited`` (T, 22, 3) keeps each foot the source stands on as still as the source keeps it.

    Over ``start:stop``, at the frames where the source stands still on a foot (its share over
    :data:`STANCE_SHARE` by :func:`pgr2m.pipeline.locomotion.standing_feet`, its ankle and toe slower than
    :data:`STILL_MPS`): the edited ankle's and toe's horizontal speed there, 90th percentile, at most the
    source's plus :data:`STANDING_SLACK_MPS`. The decoder's change of a foot-placing edit "reached" its target
    while it slid the feet the source stood on (a Bandai Namco elderly walk's "feet together": the toes at 0.29
    m/s, against 0.06 on the body's own move)."""
    from pgr2m.pipeline.locomotion import standing_feet

    src = np.asarray(source, dtype=np.float64)
    out = np.asarray(edited, dtype=np.float64)
    share = standing_feet(src, fps)[0][start:stop]                                     # (n, 2)
    for f, joints in enumerate(((7, 10), (8, 11))):
        own = np.linalg.norm(np.diff(src[start:stop][:, joints][..., [0, 2]], axis=0), axis=-1).max(-1) * fps
        got = np.linalg.norm(np.diff(out[start:stop][:, joints][..., [0, 2]], axis=0), axis=-1).max(-1) * fps
        still = (share[1:, f] > STANCE_SHARE) & (share[:-1, f] > STANCE_SHARE) & (own < STILL_MPS)
        if still.any() and np.percentile(got[still], 90) > np.percentile(own[still], 90) + STANDING_SLACK_MPS:
            return False
    return True
