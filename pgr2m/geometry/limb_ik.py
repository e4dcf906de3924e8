"""Two-bone inverse kinematics: a limb (root → middle → end) reaching for a target, its bones kept.

The one two-bone solver of the project: the pose moves of editing (an arm reaching, a leg crouching), the motion
clean-up (a planted foot held in place while the hip moves) and retargeting's leg IK (with a soft reach).
Positions (..., 3) in metres, conventions of :mod:`pgr2m.geometry.rotations`.

The solution is the classic triangle: with d = |target − root| clipped to what the two bones reach
(|l₁ − l₂| + ε ≤ d ≤ l₁ + l₂ − ε), the middle joint lies x = (l₁² − l₂² + d²) / 2d along the reach direction and
h = √(l₁² − x²) across it. *Across* is the pole: the first of ``hints`` with a part perpendicular to the reach
(the limb's current bend, so a knee keeps pointing where it pointed), the later hints as fall-backs for a limb
at full stretch, whose bend plane is undefined.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["LimbPose", "two_bone_ik", "REACH_SLACK_M"]

REACH_SLACK_M = 1e-3   # the reach stays this far inside the limb's range (a fully straight limb has no plane)


class LimbPose(NamedTuple):
    """The solved middle joint and end joint, (..., 3) each."""

    middle: np.ndarray
    end: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def two_bone_ik(root: np.ndarray, target: np.ndarray, upper: np.ndarray, lower: np.ndarray,
                hints: Sequence[np.ndarray], slack: float = REACH_SLACK_M, soft_from: float | None = None
                ) -> LimbPose:
    """Place a limb's middle and end joints with the end as near ``target`` as the bones reach.

    ``root``, ``target`` (..., 3); ``upper``, ``lower`` (...,) the bone lengths (root → middle, middle → end);
    ``hints`` one or more (..., 3) directions for the middle joint's side, in order of preference (the first
    one with a part across the reach wins; the last is used as it is). ``soft_from`` (a fraction of the limb's
    length ℓ, e.g. 0.98, or one per limb pose (...,)): beyond s = soft_from·ℓ the reach approaches full
    extension smoothly, s + (ℓ − s)(1 − e^(−(d − s)/(ℓ − s))) for a target at distance d, so that the middle joint
    does not snap when a target comes back within reach (soft_from 1: a hard clamp).
    """
    if not hints:
        raise ValueError("two_bone_ik needs at least one pole hint")
    to = target - root
    d = np.linalg.norm(to, axis=-1)
    if soft_from is not None:
        full = upper + lower
        soft = soft_from * full
        over = np.maximum(d - soft, 0.0)
        room = np.maximum(full - soft, 1e-12)                      # soft_from 1: a hard clamp at full reach
        d = np.where(d > soft, soft + (full - soft) * (1 - np.exp(-over / room)), d)
    d = np.clip(d, np.abs(upper - lower) + slack, upper + lower - slack)
    a = _unit(to)
    x = (upper ** 2 - lower ** 2 + d ** 2) / (2 * d)            # along a, from the root to the middle's foot
    h = np.sqrt(np.maximum(upper ** 2 - x ** 2, 0.0))

    def across(v: np.ndarray) -> np.ndarray:
        return v - (v * a).sum(-1, keepdims=True) * a

    pole = across(hints[-1])
    for hint in reversed(hints[:-1]):
        cand = across(hint)
        pole = np.where(np.linalg.norm(cand, axis=-1, keepdims=True) > 1e-3, cand, pole)
    b = _unit(pole)
    return LimbPose(root + x[..., None] * a + h[..., None] * b, root + d[..., None] * a)
