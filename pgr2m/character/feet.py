"""A character's feet in a transfer: how a motion's foot stands flat, toes bent off the floor, a leg onto its ankle.

Used by :mod:`.transfer`: :func:`flat_foot` measures a motion's (or a character's take's) flat foot — ankle and
toe heights and the ankle → ball pitch where the toe is slow and low — so that the character's foot is set flat
the way the motion's stands; :func:`toes_off_floor` bends the toe joint up about the ball where T2M, which has no
toe joint, would carry the toes into the floor as the heel rises; :func:`leg_two_bone` places a knee for a hip
and an ankle target, straight where the motion's own leg is straight. Floor at y = 0, metres, Y up; shapes: T
frames, J joints; quaternions (w, x, y, z).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from pgr2m.geometry.limb_ik import two_bone_ik
from pgr2m.geometry.rotations import qmul, qrot
from pgr2m.geometry.time_filters import gaussian_nearest, minimum_nearest

__all__ = ["FlatFoot", "flat_foot", "pitch_deg", "toes_off_floor", "leg_two_bone"]


class FlatFoot(NamedTuple):
    """How a foot stands flat: ankle and toe heights (metres, over the floor at y = 0), pitch, length."""

    ankle_m: float
    pitch_deg: float  # the ankle → toe (ball) direction below horizontal: negative, toes down
    toe_m: float = 0.0
    reach_m: float = 0.0  # the ankle → toe distance along the floor
    frames: np.ndarray | None = None  # (T,) bool: the flat frames measured


def pitch_deg(v: np.ndarray) -> np.ndarray:
    """(...,) the pitch of directions ``v`` (..., 3) above the horizontal, degrees (negative: pointing down)."""
    return np.degrees(np.arctan2(v[..., 1], np.linalg.norm(v[..., [0, 2]], axis=-1)))


def flat_foot(positions: np.ndarray, ankle: int, toe: int, fps: float, scale: float = 1.0) -> FlatFoot | None:
    """Measure a motion's flat foot: the median ankle height and pitch over its flat frames.

    ``positions`` (T, J, 3), floor at y = 0; flat frames: the toe slow and low, and the ankle low. None: fewer
    than 3 such frames."""
    a, t = positions[:, ankle].astype(np.float64), positions[:, toe].astype(np.float64)
    speed = np.r_[0.0, np.linalg.norm(np.diff(t, axis=0), axis=-1) * fps]
    low = (t[:, 1] < np.percentile(t[:, 1], 10) + 0.02 * scale) & (a[:, 1] < np.percentile(a[:, 1], 10) + 0.03 * scale)
    sel = low & (speed < 0.2 * scale)
    if sel.sum() < 3:
        return None
    return FlatFoot(float(np.median(a[sel, 1])), float(np.median(pitch_deg(t[sel] - a[sel]))),
                    float(np.median(t[sel, 1])), float(np.median(np.linalg.norm((t[sel] - a[sel])[:, [0, 2]],
                                                                                axis=-1))), sel)


def toes_off_floor(dp: torch.Tensor, ball: torch.Tensor, rest: torch.Tensor, c: int, ankle: int,
                    kids: list[int], fps: float) -> torch.Tensor:
    """Return the toe joint's rotation (T, 4): its parent's (``dp``), bent up where the toes would go under.

    T2M has no toe joint to follow, so the toes kept their rest turn relative to the foot: as the heel rose before
    toe-off they went ~2 cm into the floor. Here they bend up about the ball (the joint, ``ball`` (T, 3)) until
    their tip is at its rest height, at most 60°. The tip: the toe joint's first child, else the foot's rest
    direction, level, half the ankle → ball length on."""
    if kids:
        toe = rest[kids[0]] - rest[c]
    else:
        foot = rest[c] - rest[ankle]
        toe = torch.tensor([float(foot[0]), 0.0, float(foot[2])], dtype=torch.float64)
        toe = 0.5 * foot.norm() * toe / toe.norm().clamp_min(1e-9)
    length = float(toe.norm())
    if length < 1e-6:
        return dp
    t = dp.shape[0]
    v = qrot(dp, toe.expand(t, 3))                                               # (T, 3) the toes, as carried
    want = float(rest[c, 1] + toe[1]) - ball[:, 1]                               # the tip's height above the ball
    pitch = torch.asin((v[:, 1] / length).clamp(-1.0, 1.0))
    goal = torch.asin((want / length).clamp(-1.0, 1.0))
    bend = (goal - pitch).clamp(0.0, np.radians(60.0)).numpy()                   # (T,) only ever up
    # eased in and out over ~0.1 s (held at its most over the window first, so the tip never dips): bent
    # frame by frame the toes turned up to 37° between two frames at 20 fps
    width = max(1, int(round(0.05 * fps)))
    bend = gaussian_nearest(-minimum_nearest(-bend, 2 * width + 1), float(width))
    bend = torch.from_numpy(bend)
    # the toes bend up as toes do, about the foot's own across axis (the one that lifts the tip at rest), turned
    # with the foot: about the level axis across the toes as carried, a foot past vertical before toe-off (the
    # motion's ankle → toe pointing back) had the bend's axis flip, and the toes turned 178° in a frame (an audit)
    up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    across = torch.cross(toe, up, dim=-1)
    if float(across.norm()) < 1e-6 * length:         # toes straight up or down at rest: +X
        across = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    axis = qrot(dp, (across / across.norm()).expand(t, 3))
    q = torch.cat((torch.cos(0.5 * bend)[:, None], axis * torch.sin(0.5 * bend)[:, None]), -1)
    return qmul(q / q.norm(dim=-1, keepdim=True), dp)


def leg_two_bone(h, a, pole, l1: float, l2: float, own_reach: torch.Tensor):
    """Place the knee for hip h and ankle target a (…, 3), bending towards ``pole``.

    The target is held within 98 % of the leg's length, or within the motion's own leg's reach ``own_reach``
    (…,) (hip → ankle over thigh + shin) where that is longer: a leg the motion holds straight is straight on the
    character too (held within 98 % throughout, a straight leg stayed bent: on a Bandai Namco walk put back on
    its own rig the knee stood 4.9 cm off and the ankle 6 mm short at every heel strike), and one it holds bent
    is not straightened (before, a target beyond that reach was softened towards full extension: the ankle
    placed about the ball at a heel strike straightened the knee to 179° for a frame and snapped it back, where
    the motion's own stood at 175°).
    """
    reach = np.maximum(0.98, own_reach.numpy()) * (l1 + l2)                       # (…,)
    h_np, a_np = h.numpy(), a.numpy()
    d = a_np - h_np
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    a_np = np.where(n > reach[..., None], h_np + d * reach[..., None] / np.maximum(n, 1e-12), a_np)
    limb = two_bone_ik(h_np, a_np, np.float64(l1), np.float64(l2), [pole.numpy()], slack=1e-6)
    return torch.from_numpy(limb.middle).to(h.dtype), torch.from_numpy(limb.end).to(h.dtype)
