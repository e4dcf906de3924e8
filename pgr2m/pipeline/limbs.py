"""Limb primitives of the pose moves: the body's facing and sides, a limb bent in its own plane or reaching.

Used by the arm and trunk moves (:mod:`.pose_moves`), the leg moves (:mod:`.leg_moves`) and the label solver
(:mod:`.label_moves`). Conventions: T2M joints (T, 22, 3), metres, Y up, the character's left at its +X when it
faces +Z; angles in degrees; bone lengths are kept. Shapes: T frames.
"""

from __future__ import annotations

import numpy as np

from pgr2m.geometry.limb_ik import two_bone_ik

__all__ = ["LEGS", "UPPER", "MIN_ELBOW_DEG", "unit", "outward", "facing", "arm_chain", "bend_in_plane",
           "bend_limb", "knee_deg", "reach_to"]

LEGS = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}           # hip, knee, ankle, foot (T2M indices)
UPPER = (3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)           # spine1 and everything above it
MIN_ELBOW_DEG = 10.0         # bending stops here (the parser's first angle bin)


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` (..., 3) scaled to length 1 (a zero vector stays near zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def outward(joints: np.ndarray, side: str) -> np.ndarray:
    """(T, 3) horizontal unit vector from the body's centre towards its ``side``: along the shoulder line."""
    lat = joints[:, 16] - joints[:, 17]                       # right → left shoulder
    lat = lat * np.array([1.0, 0.0, 1.0])
    return unit(lat if side == "left" else -lat)


def arm_chain(side: str) -> tuple[int, int, int]:
    """Return the ``side`` arm's shoulder, elbow and wrist (T2M indices)."""
    return (16, 18, 20) if side == "left" else (17, 19, 21)      # shoulder, elbow, wrist (T2M indices)


def bend_in_plane(joints: np.ndarray, side: str, degrees: float | None, delta: float = 0.0,
                 chain: tuple[int, int, int] | None = None, carry: tuple[int, ...] = (),
                 backwards: bool = False) -> np.ndarray:
    """Turn the forearm (or ``chain``'s lower segment) in the limb's own plane.

    The middle joint's angle becomes ``degrees`` (None: current − ``delta``); a straight limb bends
    forwards (``backwards``: a knee's shin)."""
    s, e, w = chain or arm_chain(side)
    out = joints.copy()
    u = unit(joints[:, s] - joints[:, e])                     # elbow → shoulder
    f = joints[:, w] - joints[:, e]
    fore = np.linalg.norm(f, axis=-1, keepdims=True)
    f = unit(f)
    cos = np.clip((u * f).sum(-1), -1.0, 1.0)
    p = f - cos[:, None] * u                                   # the forearm's part across the upper arm
    # a straight arm has no plane of its own: bend it forwards (the body's facing direction)
    forward = facing(joints) * (-1.0 if backwards else 1.0)
    forward = forward - (forward * u).sum(-1, keepdims=True) * u
    # … and a nearly straight one a plane that does not flip from frame to frame: towards the front, more so
    # the straighter it is (the bias fades out once the limb is bent 30°)
    across = np.linalg.norm(p, axis=-1, keepdims=True)
    p = unit(p + np.maximum(0.5 - across, 0.0) * unit(forward))
    target = np.degrees(np.arccos(cos)) - delta if degrees is None else np.full(cos.shape, degrees)
    a = np.radians(np.clip(target, MIN_ELBOW_DEG, 180.0))[:, None]
    out[:, w] = joints[:, e] + fore * (np.cos(a) * u + np.sin(a) * p)
    for c in carry:
        out[:, c] = joints[:, c] + (out[:, w] - joints[:, w])
    return out


def bend_limb(joints: np.ndarray, chain: tuple[int, int, int], degrees: np.ndarray, carry: tuple[int, ...] = (),
              backwards: bool = False) -> np.ndarray:
    """Bend the limb ``chain`` (root, middle, end T2M joints) in its own plane to ``degrees`` (T,).

    The angle is the middle joint's; the end and ``carry`` joints are moved (a knee: ``backwards``, its
    shin turns back)."""
    return bend_in_plane(np.asarray(joints, dtype=np.float64), "left", degrees, chain=chain, carry=carry,
                        backwards=backwards)


def facing(joints: np.ndarray) -> np.ndarray:
    """(T, 3) the body's horizontal facing direction (the shoulder line's normal; left × up)."""
    return np.cross(outward(joints, "left"), np.array([0.0, 1.0, 0.0]))


def knee_deg(joints: np.ndarray, side: str) -> np.ndarray:
    """(T,) the ``side`` knee's angle between thigh and shin, degrees (180: straight)."""
    h, k, a, _ = LEGS[side]
    u, f = unit(joints[:, h] - joints[:, k]), unit(joints[:, a] - joints[:, k])
    return np.degrees(np.arccos(np.clip((u * f).sum(-1), -1.0, 1.0)))


def reach_to(joints: np.ndarray, side: str, target: np.ndarray, chain: tuple[int, int, int] | None = None,
           carry: tuple[int, ...] = (), lengths: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Reach the chain's end to ``target`` (T, 3) by two-bone IK (:func:`pgr2m.geometry.limb_ik.two_bone_ik`).

    The end (default the ``side`` arm's wrist) goes to ``target`` — as near as the limb reaches —, its root
    fixed, the middle joint in the plane of root, target and its current position (which keeps the limb's
    bend direction). ``carry`` joints translate with the end (a foot with its ankle). ``lengths`` (T,) × 2:
    the two bones, when ``joints`` has the root already moved."""
    s, e, w = chain or arm_chain(side)
    out = joints.copy()
    l1, l2 = lengths or (np.linalg.norm(joints[:, e] - joints[:, s], axis=-1),
                         np.linalg.norm(joints[:, w] - joints[:, e], axis=-1))
    # the middle joint's side: where it is now; for a limb at full stretch, a knee forwards, an elbow down (or
    # backwards when the arm itself points down)
    forward = facing(joints)
    knee = chain is not None and e in (4, 5)
    if knee:
        # a knee bends forwards: its current side (as a fraction of the thigh) plus the facing direction, so
        # a leg near full stretch, or a target that moves past the knee's side, never flips it backwards
        hints = [(joints[:, e] - joints[:, s]) / np.maximum(l1, 1e-9)[:, None] + forward]
    else:
        hints = [joints[:, e] - joints[:, s], np.broadcast_to([0.0, -1.0, 0.0], forward.shape), -forward]
    limb = two_bone_ik(joints[:, s], target, l1, l2, hints)
    out[:, e] = limb.middle
    out[:, w] = limb.end
    for c in carry:
        out[:, c] = joints[:, c] + (out[:, w] - joints[:, w])
    return out
