"""Locomotion moves: instructions about where and how fast the body travels ("turn left", "walk faster", "stop").

Every other editing rule keeps the root's path (:mod:`pgr2m.pipeline.pose_moves` moves limbs relative to the
root). A locomotion move changes the path itself, inside the span only, starting from the span's first frame
(where the moved body *is* the source, so the first seam is continuous by construction):

* **turn** (side left / right, ``degrees``): the heading turns by ``degrees`` (towards the character's left
  = about +Y, its facing +Z turning to +X) with an eased rate over the first half of the span, then holds. The
  source's own travel, frame by frame, is turned with the heading, and so is the body about the root;
* **pace** (``factor`` = the speed multiplier; 0 = stop): the span replays the source's own motion at
  ``factor`` times its rate from the span's first frame, poses and path (linearly interpolated between source
  frames): a faster walk takes faster steps along the source's path, a stop holds the first frame's pose where
  it is. Past the source's last frame the replay holds that frame (the report says so).

Outside the span the motion stays the source exactly; where the span has source frames after it the edit
blends back into the source over the last seam (:mod:`pgr2m.pipeline.edit_span`), so the path rejoins the
source's there — a turn inside a span that ends before the motion does is a detour.

Conventions: T2M joints (T, 22, 3), metres, Y up. Shapes: T frames, n = b − a span frames.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pgr2m.errors import InputError
from pgr2m.pipeline.pose_moves import PoseMove

__all__ = ["LOCOMOTION_MOVES", "is_locomotion", "locomote", "locomotion_quantity", "heading_deg", "heading_rad",
           "turn_y", "TURN_DEG", "FASTER", "SLOWER"]

LOCOMOTION_MOVES = ("turn", "pace")
#: "turn left": a quarter turn ("slightly" halves it, "more" doubles it: about-face)
TURN_DEG = 90.0
#: "walk faster" → 1.5 × the source's rate ("much" 2 ×, "slightly" 1.25 ×); "walk slower" → 1 / (1 + that)
FASTER = 0.5
SLOWER = 1.0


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


def _sample(joints: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``joints`` (T, J, 3) at fractional frame ``times`` (n,), linearly between neighbours."""
    lo = np.clip(np.floor(times).astype(int), 0, joints.shape[0] - 1)
    hi = np.minimum(lo + 1, joints.shape[0] - 1)
    f = (times - lo)[:, None, None]
    return joints[lo] * (1.0 - f) + joints[hi] * f


def locomote(joints: np.ndarray, start: int, stop: int, move: PoseMove) -> tuple[np.ndarray, list[str]]:
    """Make ``move`` on the span [start, stop) of ``joints`` (T, 22, 3) → (n, 22, 3) float64, notes."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise InputError(f"locomotion moves need T2M joints (T, 22, 3); got shape {j.shape}")
    t, n = j.shape[0], stop - start
    if not 0 <= start < stop <= t:
        raise InputError(f"frames {start}:{stop} are not a span inside the motion's {t} frames")
    notes: list[str] = []
    if move.kind == "turn":
        if move.side not in ("left", "right"):
            raise InputError(f"a turn needs side left or right; got {move.side!r}")
        sign = 1.0 if move.side == "left" else -1.0
        over = max((n - 1) // 2, 1)
        phi = sign * np.radians(move.degrees) * _ease(np.clip(np.arange(n) / over, 0.0, 1.0))       # (n,)
        span = j[start:stop]
        root = span[:, 0]
        steps = np.diff(root, axis=0) * np.array([1.0, 0.0, 1.0])                                     # (n − 1, 3)
        path = np.concatenate([root[:1], root[:1] + np.cumsum(turn_y(steps, phi[1:]), axis=0)])
        path[:, 1] = root[:, 1]
        return turn_y(span - root[:, None], phi) + path[:, None], notes
    if move.kind == "pace":
        times = start + float(move.factor) * np.arange(n)
        if times[-1] > t - 1:
            k = int(np.argmax(times > t - 1))
            notes.append(f"at {move.factor:g}× the span runs past the source's last frame from span frame {k}; "
                         "it holds that frame")
        return _sample(j, np.minimum(times, t - 1)), notes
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
