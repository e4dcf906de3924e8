"""Label moves: a ``--set "<category>: <label>"`` made on the body, so the motion says what the label says.

A pose code is a bin of one measured value (paper Sec. III-B): an elbow angle, a hand-to-hand distance, a
foot's height above the ground, … Setting a code and decoding leaves the decoder free to disagree (the default
model made an elbow *straighter* when it was set to 90–100°). A label move instead turns the limb the category
is about until the category's own measurement (:func:`pgr2m.posecodes.measure.measure`) lies inside the
asked bin, aiming at the bin's middle part, frame by frame, and touches nothing else:

* the *drivers* are the bones of the limbs the category's moving joints belong to (an arm: upper arm and
  forearm; a leg: thigh and shin); a category of the trunk alone (e.g. the torso's orientation) turns the upper
  body about the pelvis;
* each driver bone gets a rotation about its parent joint, carried by everything below it; bone lengths are
  kept; the rotations minimise the distance of the value to the bin plus a small cost on their size and on
  their change from frame to frame (smooth in time: a label whose value jumps between frames, such as ground
  contact in a walk, may not make the limb jump with it).

Values are measured as the pose codes are, in the frame of the source's first frame (facing +Z, its left at
+X: relX/relZ are along those axes); ``heading`` is the rotation about Y into that frame.

Shapes: n frames, J = 22 joints, D drivers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.errors import InputError
from pgr2m.pipeline.leg_moves import one_knee
from pgr2m.pipeline.limbs import LEGS, bend_limb
from pgr2m.posecodes.measure import measure
from pgr2m.posecodes.tables import CATEGORIES, KINDS, KindName

__all__ = ["LabelGoal", "label_goal", "bin_range", "label_drivers", "solve_labels"]

_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)   # T2M
# 27-joint index → the limb that moves it; the drivers are the limb's bones (child joints, turned about their parent)
_LIMB_OF = {18: "left arm", 20: "left arm", 22: "left arm", 24: "left arm",
            19: "right arm", 21: "right arm", 23: "right arm", 25: "right arm",
            4: "left leg", 7: "left leg", 10: "left leg", 5: "right leg", 8: "right leg", 11: "right leg"}
_DRIVERS = {"left arm": (18, 20), "right arm": (19, 21), "left leg": (4, 7), "right leg": (5, 8), "trunk": (3,)}
_CARRY = {7: (10,), 8: (11,)}                                  # a shin carries its foot
_TRUNK = {3, 6, 9, 12, 13, 14, 15, 16, 17, 26}
#: the value's natural scale per unit (a 10° or 5 cm miss costs the same)
_SCALE = {"deg": 10.0, "m": 0.05}
#: the cost of a driver's turn changing from one frame to the next (per rad²), against a 5 cm / 10° miss costing 1:
#: a turn that jumps 0.1 rad between frames costs as much as that miss. Weaker (1) left a label on a walk
#: (ground contact, hand above the shoulder) jittering at 6.4 m/s, half again the walk's own peak, so no blend
#: could bring its seams under that peak (bench/bench_edits.py)
SMOOTH = 100.0


class LabelGoal(NamedTuple):
    """Category ``category`` into bin ``bin`` (body convention): values in (``low``, ``high``]."""

    category: int
    bin: int
    low: float
    high: float


def bin_range(category: int, b: int) -> tuple[float, float]:
    """(low, high] of bin ``b`` of ``category`` in its unit (±inf at the open ends)."""
    thr = KINDS[CATEGORIES[category].kind].thresholds
    lo = -np.inf if b == 0 else thr[b - 1]
    hi = np.inf if b == len(thr) else thr[b]
    return float(lo), float(hi)


def label_goal(category: int, b: int) -> LabelGoal:
    """Return the goal of moving ``category`` into bin ``b``, with the bin's value range."""
    return LabelGoal(category, b, *bin_range(category, b))


def _aim(goal: LabelGoal) -> tuple[float, float]:
    """Return the part of the bin aimed at: its middle half, or past the threshold at an open end.

    At an open end the aim is beyond the threshold by a quarter of the neighbouring bin (angles stay within
    0–180°, relV within 0–90°).
    """
    lo, hi = goal.low, goal.high
    thr = KINDS[CATEGORIES[goal.category].kind].thresholds
    width = (thr[-1] - thr[0]) / max(len(thr) - 1, 1) if len(thr) > 1 else 0.1
    if np.isfinite(lo) and np.isfinite(hi):
        q = 0.25 * (hi - lo)
        return lo + q, hi - q
    if np.isfinite(hi):
        return -np.inf, hi - 0.25 * width
    return lo + 0.25 * width, np.inf


def label_drivers(categories: Sequence[int]) -> tuple[int, ...]:
    """Find the driver bones (their child joints, ascending) that move ``categories``' joints."""
    out: set[int] = set()
    for c in categories:
        joints = CATEGORIES[c].joints
        limbs = {_LIMB_OF[j] for j in joints if j in _LIMB_OF}
        if not limbs and set(joints) & _TRUNK:
            limbs = {"trunk"}
        for limb in limbs:
            out |= set(_DRIVERS[limb])
    return tuple(sorted(out))


def _axis_angle(r: torch.Tensor) -> torch.Tensor:
    """(…, 3) rotation vectors → (…, 3, 3) matrices (Rodrigues)."""
    theta = r.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    k = r / theta
    kx, ky, kz = k.unbind(-1)
    zero = torch.zeros_like(kx)
    km = torch.stack((zero, -kz, ky, kz, zero, -kx, -ky, kx, zero), -1).reshape(*r.shape[:-1], 3, 3)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    eye = torch.eye(3, dtype=r.dtype).expand_as(km)
    return eye + s * km + (1 - c) * (km @ km)


def _pose(joints: torch.Tensor, drivers: Sequence[int], rot: torch.Tensor) -> torch.Tensor:
    """Turn each driver bone of ``joints`` (n, J, 3) by its rotation about its parent joint.

    Driver bone i turns by ``rot[:, i]``, every joint below it carried along.
    """
    mats = _axis_angle(rot)                                                 # (n, D, 3, 3)
    acc: list[torch.Tensor | None] = [None] * joints.shape[1]               # accumulated turn of each bone
    out = [joints[:, 0]]
    index = {d: i for i, d in enumerate(drivers)}
    for j in range(1, joints.shape[1]):
        p = _PARENTS[j]
        turn = acc[p]
        if j in index:
            turn = mats[:, index[j]] if turn is None else turn @ mats[:, index[j]]
        acc[j] = turn
        bone = joints[:, j] - joints[:, p]
        out.append(out[p] + (bone if turn is None else (turn @ bone[..., None])[..., 0]))
    return torch.stack(out, 1)


LEG_KNEES = {knee: side for side, (_, knee, _, _) in LEGS.items()}   # T2M knee joints → their side

def solve_labels(joints: np.ndarray, goals: Sequence[LabelGoal], heading: np.ndarray,
                 steps: int = 250, fps: float = 20.0) -> np.ndarray:
    """``joints`` (n, 22, 3) world at ``fps``, with the label moves of ``goals`` made (a new float64 array).

    ``heading`` (3, 3): the rotation about Y into the codes' measuring frame. When every frame is inside
    every goal's aim already, nothing moves. A knee's angle is set as "bend the knee" sets it
    (:func:`pgr2m.pipeline.leg_moves.one_knee`: a standing foot stays on the floor, the body sinks or the heel
    lifts); turning the shin alone, ``--set "right knee: bent 110-120 deg"`` lifted a standing foot 23 cm off
    the floor for the whole span (an audit, on four Bandai Namco takes)."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise InputError(f"label moves need T2M joints (n, 22, 3); got shape {j.shape}")
    if not goals:
        return j.copy()
    drivers = label_drivers([g.category for g in goals])
    if not drivers:
        names = ", ".join(CATEGORIES[g.category].name for g in goals)
        raise InputError(f"no limb moves the joints of {names}; such a label cannot be set on the body")
    angles = [g for g in goals if CATEGORIES[g.category].kind is KindName.ANGLE]
    for g in angles:                   # an elbow or knee: bent in its own plane to the nearest part of the aim
        a, b, c = CATEGORIES[g.category].joints
        lo, hi = _aim(g)
        now = measure(torch.as_tensor(j))[:, g.category].numpy()
        aim = np.clip(now, max(lo, 0.0), min(hi, 180.0))
        if b in LEG_KNEES:
            j = one_knee(j, LEG_KNEES[b], aim, fps)
        else:
            j = bend_limb(j, (a, b, c), aim, carry=_CARRY.get(c, ()))
    goals = [g for g in goals if g not in angles]
    if not goals:
        return j
    drivers = label_drivers([g.category for g in goals])
    h = torch.as_tensor(np.asarray(heading, dtype=np.float64))
    base = torch.as_tensor(j)
    cats = [g.category for g in goals]
    aims = [_aim(g) for g in goals]
    lo = torch.tensor([a[0] for a in aims], dtype=torch.float64)
    hi = torch.tensor([a[1] for a in aims], dtype=torch.float64)
    scale = torch.tensor([_SCALE[KINDS[CATEGORIES[c].kind].unit] for c in cats], dtype=torch.float64)

    def values(x: torch.Tensor) -> torch.Tensor:
        return measure(x @ h.T)[:, cats]                                    # (n, G)

    def miss(v: torch.Tensor) -> torch.Tensor:
        return (torch.relu(lo - v) + torch.relu(v - hi)) / scale

    with torch.no_grad():
        todo = miss(values(base)).amax(-1) > 0                              # (n,) frames outside the aim
    if not bool(todo.any()):
        return j.copy()
    # a small start off zero: Rodrigues' gradient is undefined at exactly no rotation
    rot = torch.full((j.shape[0], len(drivers), 3), 1e-4, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([rot], lr=0.03)
    with torch.enable_grad():
        _descend(opt, rot, base, drivers, values, miss, steps)
    with torch.no_grad():
        out = _pose(base, drivers, rot).numpy()
    return out


def _descend(opt, rot, base, drivers, values, miss, steps: int) -> None:
    for _ in range(steps):
        opt.zero_grad()
        x = _pose(base, drivers, rot)
        loss = (miss(values(x)) ** 2).sum() + 1e-3 * (rot ** 2).sum()
        if rot.shape[0] > 1:
            loss = loss + SMOOTH * ((rot[1:] - rot[:-1]) ** 2).sum()
        loss.backward()
        opt.step()
