"""Foot locking: planted feet held where they stand, legs re-solved by two-bone IK.

Where the legs cannot reach, the root is lowered or moved.

For each foot joint (ankle, toe) and each run of contact frames, the joint is held at one point: the run's mean
horizontal position, its vertical path moved as a whole to the floor plus the joint's flat-foot height (plus
the run's own height over the floor, up to ``max_above``). The correction (held − current) is 1 inside
the run and fades out over ``blend`` frames on either side with a smoothstep, so locking begins and ends without a
pop; between two close runs the two fades are mixed. The foot pivots about whichever joint is planted: the heel
(ankle) when it is, else the toe — a foot rolling onto its toes keeps the toe fixed and the ankle rises about it.
Where both are, a real foot (``own_shape``: mocap, files) is held at its toe and keeps its own shape about it, a
model's at its heel with the toe at the foot's length (:func:`place_legs`).

The hip must reach the held ankle: where the leg would have to be longer than ``reach`` × its length (a model's:
than its own stretch or ``soft_reach`` × its length, whichever is longer, so that a hold does not snap its knee
straight), the whole body is moved (down, and sideways when even a straight vertical leg is too short) by the
smallest offset, spread over the neighbouring frames and smoothed so the body does not bob; :func:`too_deep` says
where that would be a crouch and :func:`fast_crossings` where two holds carry the foot faster than it moved, for the
stage to let those holds go. The leg is then solved by :func:`pgr2m.geometry.limb_ik.two_bone_ik` with the knee kept
on the side it was bending to, and no foot joint ends below its floor clearance (a model's foot that came down into
the floor is eased onto it, :data:`LIFT_EASE_S`). *The side it was bending to* is taken relative to the leg itself:
the input knee's direction is turned by the shortest rotation that takes the input leg's axis (hip → ankle) to the
solved one (hip → held ankle); a nearly straight knee, whose own side is a millimetre of rounding, takes its
neighbours' (:func:`_knee_side`). Taken as it is, the input knee follows the input's sliding ankle, so a held leg's
knee would swing about its axis with every slide it no longer makes (on the built-in model's in-place motions the
knees' acceleration after clean-up fell 0.98 / 1.11 → 0.79 / 0.86 m/s² with this, real clips' 0.20 → 0.19).

Shapes: T frames, J joints, J_f = 4 foot joints (left ankle, left toe, right ankle, right toe).
"""

from __future__ import annotations

import numpy as np

from pgr2m.cleanup.contacts import contact_runs
from pgr2m.cleanup.legs import Leg, Legs
from pgr2m.geometry.limb_ik import two_bone_ik
from pgr2m.geometry.rotations_np import qbetween, qrot
from pgr2m.geometry.time_filters import gaussian_nearest, minimum_nearest

__all__ = ["spread", "held_offsets", "root_offset", "too_deep", "fast_crossings", "place_legs", "fade_weights"]

_UP = np.array([0.0, 1.0, 0.0])
IK_SLACK_M = 1e-6      # a straight leg stays straight (a knee bent by 1 mm of slack would move 2 cm)
KNEE_SIDE_M = 0.01     # a knee standing off its leg by less than ~this takes its side from its neighbours
KNEE_SIDE_S = 0.1      # over about this long (σ of their average)
OWN_STRETCH_SLACK = 0.005  # a model's held leg may stretch this share of its length past its own (with soft_reach):
#                            none lowered every standing body ~2.4 mm and CoMo's cleaned FID went 0.366 → 0.446
#                            (docs/cleanup.md, "A model's held leg is not snapped straight")
CROSSING_ACCEL_MARGIN = 2.0   # a crossing between two holds is too abrupt past this × the input foot's own peak
CROSSING_ACCEL_FLOOR_MPS2 = 2.0  # acceleration (that taken as at least this): :func:`fast_crossings`
LIFT_EASE_S = 0.05     # a foot lifted onto the floor eases onto it (σ): a straight leg's knee turned a kink into a jolt
OWN_REACH = 0.95       # a real foot's hold may stretch its leg to this share of its length, or as far as the input's


def _fall(x: np.ndarray) -> np.ndarray:
    """1 at x = 0 falling smoothly (smoothstep) to 0 at x ≥ 1."""
    x = np.clip(x, 0.0, 1.0)
    return 1.0 - x * x * (3.0 - 2.0 * x)


def fade_weights(mask: np.ndarray, blend: int) -> np.ndarray:
    """(T,) 1 on ``mask`` frames, fading to 0 over ``blend`` frames away from them."""
    return spread(np.zeros((mask.shape[0], 1)), mask, blend)[1]


def spread(values: np.ndarray, mask: np.ndarray, blend: int) -> tuple[np.ndarray, np.ndarray]:
    """Carry ``values`` (T, N) known on ``mask`` frames into the other frames, fading over ``blend`` frames.

    The fade starts from the nearest known frame on each side. Returns the values (T, N) and the fade
    weight (T,) in [0, 1]."""
    t = mask.shape[0]
    idx = np.arange(t)
    prev = np.maximum.accumulate(np.where(mask, idx, -1))
    nxt = np.minimum.accumulate(np.where(mask, idx, t)[::-1])[::-1]
    span = float(blend + 1)
    w1 = np.where(prev >= 0, _fall((idx - prev) / span), 0.0)
    w2 = np.where(nxt < t, _fall((nxt - idx) / span), 0.0)
    v1, v2 = values[np.clip(prev, 0, t - 1)], values[np.clip(nxt, 0, t - 1)]
    total = w1 + w2
    out = (w1[:, None] * v1 + w2[:, None] * v2) / np.maximum(total, 1.0)[:, None]
    return out, np.minimum(total, 1.0)


def held_offsets(feet: np.ndarray, contacts: np.ndarray, floor: float, flat_heights: np.ndarray, blend: int,
                 max_above: float) -> tuple[np.ndarray, np.ndarray]:
    """Corrections (T, J_f, 3) that hold each foot joint during its contact runs, and their weights (T, J_f).

    Heights: the run keeps its own vertical path (a heel settling, a toe rolling), moved as a whole so that its
    mean sole height is on the floor, or up to ``max_above`` over it where it was (a real foot stands a few
    mm higher or lower from step to step; two legs may differ in length)."""
    t, k, _ = feet.shape
    offsets = np.zeros((t, k, 3))
    weights = np.zeros((t, k))
    for j in range(k):
        held = np.zeros((t, 3))
        for a, b in contact_runs(contacts[:, j]):
            held[a:b, [0, 2]] = feet[a:b, j][:, [0, 2]].mean(axis=0)
            level = float(feet[a:b, j, 1].mean())
            above = level - flat_heights[j] - floor
            held[a:b, 1] = feet[a:b, j, 1] + (floor + flat_heights[j] + min(max(above, 0.0), max_above) - level)
        offsets[:, j], weights[:, j] = spread(held - feet[:, j], contacts[:, j], blend)
    return offsets, weights


def fast_crossings(feet: np.ndarray, planted: np.ndarray, offsets: np.ndarray, fps: float, blend: int,
                   margin: float) -> np.ndarray:
    """(T, J_f) the ends of holds to let go because the foot crosses between two holds faster than it moved.

    Two contacts of a joint a short gap apart (at most 2 × ``blend`` frames) are joined by the fades of both
    holds: the held joint crosses from one held place to the other within the gap. Where the model's contact
    channels call a foot planted through most of a step, the places lie 20–38 cm apart and the gap is a frame or
    two: the foot slid across at up to 2.6 m/s where the input's took 0.35 s, and the knee popped. Where the
    held path inside the gap and ``blend`` frames around it is faster than ``margin`` × the input joint's own
    fastest there, or its peak acceleration more than :data:`CROSSING_ACCEL_MARGIN` × the input's (a wave's
    first frames: a foot the channels called planted while it stepped at 0.8 m/s stood still for two frames
    and then went at once, the knee 6.5 → 14.8 m/s²), the last frame of the first hold and the first of the
    second are returned (each kept if it is its hold's only frame); ``feet`` (T, J_f, 3) the input, ``offsets``
    from :func:`held_offsets`."""
    t, k, _ = feet.shape
    out = np.zeros((t, k), dtype=bool)
    held = feet + offsets
    for j in range(k):
        runs = contact_runs(planted[:, j])
        for (a, b), (c, d) in zip(runs[:-1], runs[1:], strict=True):
            if c - b > 2 * blend:
                continue
            lo, hi = max(0, b - blend), min(t, c + blend)
            path = np.diff(held[lo:hi, j][:, [0, 2]], axis=0)                 # steps along the floor, per frame
            own = np.diff(feet[lo:hi, j][:, [0, 2]], axis=0)
            fast = (np.linalg.norm(path, axis=-1).max(initial=0.0) * fps
                    > margin * np.linalg.norm(own, axis=-1).max(initial=0.0) * fps + 1e-6)
            if not fast and hi - lo >= 3:                   # nor from still to the input's speed at once
                pa = np.linalg.norm(np.diff(path, axis=0), axis=-1).max() * fps ** 2
                oa = np.linalg.norm(np.diff(own, axis=0), axis=-1).max() * fps ** 2
                fast = pa > CROSSING_ACCEL_MARGIN * max(oa, CROSSING_ACCEL_FLOOR_MPS2)
            if not fast:
                continue
            if b - a > 1:
                out[b - 1, j] = True
            if d - c > 1:
                out[c, j] = True
    return out


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    return gaussian_nearest(x, sigma) if sigma > 0 else x


def _lowering(pos: np.ndarray, legs: Legs, ankle_targets: np.ndarray, weights: np.ndarray, reach: float,
              soft_reach: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Per leg, how far the body must come down (T, 2; ≤ 0) and move sideways (T, 2, 3) for its held ankle.

    A leg reaches ``reach`` of its length; with ``soft_reach`` no further than that share or the input's own
    stretch + :data:`OWN_STRETCH_SLACK`, whichever is longer (frames where the leg is not held need nothing)."""
    t = pos.shape[0]
    down = np.zeros((t, 2))
    side = np.zeros((t, 2, 3))
    for s, leg in enumerate(legs):
        hip = pos[:, leg.hip]
        full = (np.linalg.norm(pos[:, leg.knee] - hip, axis=-1)
                + np.linalg.norm(pos[:, leg.ankle] - pos[:, leg.knee], axis=-1))
        share = np.full(t, reach)
        if soft_reach is not None:
            own = np.linalg.norm(pos[:, leg.ankle] - hip, axis=-1) / np.maximum(full, 1e-9)
            share = np.minimum(share, np.maximum(own + OWN_STRETCH_SLACK, soft_reach))
        length = share * full
        v = ankle_targets[:, s] - hip
        flat = np.hypot(v[:, 0], v[:, 2])
        too_far = np.maximum(flat - 0.97 * length, 0.0)             # even a vertical leg would not reach
        held = weights[:, s] > 0
        side[:, s, [0, 2]] = np.where(held, too_far, 0.0)[:, None] * v[:, [0, 2]] / np.maximum(flat, 1e-9)[:, None]
        flat = np.minimum(flat, 0.97 * length)
        need = ankle_targets[:, s, 1] + np.sqrt(length ** 2 - flat ** 2) - hip[:, 1]    # ≤ 0: lower the hip
        down[:, s] = np.minimum(np.where(held, need, 0.0), 0.0)
    return down, side


def too_deep(pos: np.ndarray, legs: Legs, ankle_targets: np.ndarray, weights: np.ndarray, reach: float,
             soft_reach: float | None, max_lower: float) -> np.ndarray:
    """(T, 2) frames where holding a leg's ankle would take the body down more than ``max_lower`` (metres)."""
    down, _ = _lowering(pos, legs, ankle_targets, weights, reach, soft_reach)
    return down < -max_lower


def root_offset(pos: np.ndarray, legs: Legs, ankle_targets: np.ndarray, weights: np.ndarray, reach: float,
                blend: int, soft_reach: float | None = None) -> np.ndarray:
    """(T, 3) the smallest smooth body offset that lets each leg reach its held ankle.

    ``ankle_targets`` (T, 2, 3) left and right held ankles, ``weights`` (T, 2) how much each is held. A leg
    stretches to ``reach`` of its length; with ``soft_reach`` (a model's feet) no further than that share or
    its own stretch (and a little slack): holding a model's sliding foot at its mean place stretched the leg from
    its own 94 % to 99.8 % of its length in three frames and back (a walk's knee 128° → 172° → 160°: a pop)."""
    t = pos.shape[0]
    need, sides = _lowering(pos, legs, ankle_targets, weights, reach, soft_reach)
    down = need.min(axis=1)
    side = sides.sum(axis=1)
    if not down.any() and not side.any():
        return np.zeros((t, 3))
    size = 2 * blend + 1
    out = np.zeros((t, 3))
    out[:, 1] = _smooth(minimum_nearest(down, size), blend / 2)
    out[:, [0, 2]] = _smooth(side[:, [0, 2]], blend / 2)
    return out


def _foot(ankle: np.ndarray, toe: np.ndarray, foot_len: np.ndarray, toe_pivot: np.ndarray, toe_held: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe targets at the foot's length, pivoting about the ankle (toe_pivot 0) or the toe (1).

    About the ankle, a held toe (weight ``toe_held``) keeps its horizontal place and takes the height the foot's
    length gives it, so an ankle that bobs moves the toe up and down, not along the floor."""
    def unit(v):
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)

    along = ankle + foot_len[:, None] * unit(toe - ankle)
    flat = np.hypot(toe[:, 0] - ankle[:, 0], toe[:, 2] - ankle[:, 2])
    drop = np.sqrt(np.maximum(foot_len ** 2 - flat ** 2, 0.0)) * np.where(toe[:, 1] > ankle[:, 1], 1.0, -1.0)
    placed = np.stack([toe[:, 0], ankle[:, 1] + drop, toe[:, 2]], axis=-1)
    w = np.where(flat < foot_len, toe_held, 0.0)[:, None]
    heel_first = (ankle, w * placed + (1 - w) * along)
    toe_first = (toe + foot_len[:, None] * unit(ankle - toe), toe)
    a = toe_pivot[:, None]
    return (1 - a) * heel_first[0] + a * toe_first[0], (1 - a) * heel_first[1] + a * toe_first[1]


def _knee_side(bend: np.ndarray, reach: np.ndarray, forward: np.ndarray, sigma: float) -> np.ndarray:
    """Return the side (T, 3) each frame's knee bends to: its own where bent, its neighbours' where straight.

    ``bend`` (T, 3) the knee's offset from the hip (leg-relative), ``reach`` (T, 3) hip → ankle; ``sigma`` frames.
    A straight leg (a real heel strike: the knee on the hip–ankle line) has no side of its own; where the body
    then comes down a little its knee took the side of a millimetre of offset, forwards or backwards (on a Bandai
    Namco walk a second clean-up bent a straight knee 3.2 cm backwards between two frames bent forwards). The
    side is the frames' own where the knee stands off its leg by well over ``KNEE_SIDE_M``, and elsewhere the
    neighbours' (their offsets averaged over ``sigma``, so the more bent count more), then forwards."""
    def unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.maximum(n, 1e-12), n

    def clear(n: np.ndarray) -> np.ndarray:                  # how well a size of offset says a side: 0.94 at 2 cm
        q = (n / KNEE_SIDE_M) ** 4
        return q / (q + 1.0)

    a, _ = unit(reach)
    off = bend - (bend * a).sum(-1, keepdims=True) * a                                   # (T, 3) across the leg
    own, n = unit(off)
    near, n_near = unit(gaussian_nearest(off, sigma))
    ahead, _ = unit(forward)
    near = clear(n_near) * near + (1.0 - clear(n_near)) * ahead
    return clear(n) * own + (1.0 - clear(n)) * near


def _solve_leg(out: np.ndarray, leg: Leg, ankle: np.ndarray, toe: np.ndarray, forward: np.ndarray,
               sigma: float) -> None:
    hip, knee = out[:, leg.hip], out[:, leg.knee]
    upper = np.linalg.norm(knee - hip, axis=-1)
    lower = np.linalg.norm(out[:, leg.ankle] - knee, axis=-1)
    foot_len = np.linalg.norm(out[:, leg.toe] - out[:, leg.ankle], axis=-1)
    old_toe = out[:, leg.toe].copy()
    bend = qrot(qbetween(out[:, leg.ankle] - hip, ankle - hip), knee - hip)      # the knee's side, leg-relative
    side = _knee_side(bend, ankle - hip, forward, sigma)
    limb = two_bone_ik(hip, ankle, upper, lower, [side, forward], slack=IK_SLACK_M)
    out[:, leg.knee] = limb.middle
    out[:, leg.ankle] = limb.end
    d = toe - limb.end
    out[:, leg.toe] = limb.end + d * (foot_len / np.maximum(np.linalg.norm(d, axis=-1), 1e-9))[:, None]
    if leg.below:
        out[:, list(leg.below)] += (out[:, leg.toe] - old_toe)[:, None]


def place_legs(pos: np.ndarray, legs: Legs, offsets: np.ndarray, weights: np.ndarray, body: np.ndarray,
               floor: float, clearance: np.ndarray, ground_root: bool = False, own_shape: bool = False,
               fps: float = 20.0) -> np.ndarray:
    """Move the body by ``body`` (T, 3) and solve each leg for its held feet; return the pose.

    ``offsets`` / ``weights`` from :func:`held_offsets` (T, J_f, 3) / (T, J_f); a free foot joint moves with the body
    (weight 0) and a held one stays (weight 1). ``clearance`` (J_f,): no foot joint ends lower than floor + it.
    ``ground_root``: joint 0 is a ground root (on the floor, the body travelling under it) and stays where it is.
    ``own_shape``: where heel and toe are both held, the toe is held and the ankle keeps the input's own place
    about it (the input's foot is a real one: its heel rises about the toe), instead of the ankle held and the
    toe put at the foot's length from it (a model's ankle bobs: its toe follows up and down, not along the
    floor). Each joint held at its own mean place, the two means are not a foot's length apart frame by frame:
    on a steep running foot 2 mm of that lifted the toe by up to 2 cm through its stance."""
    out = pos + body[:, None]
    if ground_root:
        out[:, 0] = pos[:, 0]
    lat = pos[:, legs.left.hip] - pos[:, legs.right.hip]
    forward = np.cross(lat, _UP)
    feet = pos[:, list(legs.feet)]                                           # (T, J_f, 3)
    targets = feet + offsets + (1.0 - weights)[..., None] * body[:, None]
    for s, leg in enumerate(legs):
        a, t = 2 * s, 2 * s + 1
        foot_len = np.linalg.norm(pos[:, leg.toe] - pos[:, leg.ankle], axis=-1)
        toe_pivot = weights[:, t] * (1.0 - weights[:, a])
        ankle, toe = _foot(targets[:, a], targets[:, t], foot_len, toe_pivot, weights[:, t])
        if own_shape:               # heel and toe held: the toe where it is held, the foot's own shape about it
            both = (weights[:, a] * weights[:, t])[:, None]
            rel = pos[:, leg.ankle] - pos[:, leg.toe]
            shaped = targets[:, t] + foot_len[:, None] * rel / np.maximum(np.linalg.norm(rel, axis=-1,
                                                                                         keepdims=True), 1e-9)
            ankle = (1.0 - both) * ankle + both * shaped
            toe = (1.0 - both) * toe + both * targets[:, t]
        lift = np.maximum(np.maximum(floor + clearance[a] - ankle[:, 1], floor + clearance[t] - toe[:, 1]), 0.0)
        if not own_shape:           # a model's foot that came down into the floor eases onto it (a real one is on it)
            lift = _eased_lift(lift, LIFT_EASE_S * fps)
        ankle[:, 1] += lift
        toe[:, 1] += lift
        if own_shape:               # a real leg is not stretched straighter than the actor held it (a knee pop)
            ankle, toe = _within_own_reach(out, pos, leg, ankle, toe)
        _solve_leg(out, leg, ankle, toe, forward, KNEE_SIDE_S * fps)
    return out


def _eased_lift(lift: np.ndarray, sigma: float) -> np.ndarray:
    """(T,) a foot's lift onto the floor eased in and out (a Gaussian of ``sigma`` frames), never below ``lift``.

    Lifted at once, a foot that came down into the floor stopped dead on it, and a nearly straight leg's knee
    turned that kink in the ankle's height into a jolt: on a generated bow 2 cm of knee in one frame (12 m/s²
    against the bow's own 5.7)."""
    if sigma <= 0 or not lift.any():
        return lift
    return np.maximum(lift, gaussian_nearest(lift, sigma))


def _within_own_reach(out: np.ndarray, pos: np.ndarray, leg: Leg, ankle: np.ndarray, toe: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Pull the held ankle (T, 3) towards the hip where it would stretch a real leg past its own extension.

    Near full extension a few mm of hip–ankle distance are centimetres of knee (at 99 % of its length a knee
    stands ~6 cm off the line): a hold 2 cm from a running foot's own place locked the knee straight for a few
    frames, 166.9° → 179.8° and back, a pop. The hip–ankle distance may grow up to ``OWN_REACH`` of the leg's
    length or the input's own (``out``'s, the body moved), whichever is longer; the toe moves with the ankle.
    Towards the hip, not back towards the input's own place: the foot then rises a little (over 26 Bandai Namco
    takes, one per action, its largest rise over the take's, median over the takes, 5.0 → 6.8 mm) rather than
    slide (their median skating after clean-up 0.009 → 0.008 m/s; back towards the input's, 0.019)."""
    hip = out[:, leg.hip]
    length = (np.linalg.norm(pos[:, leg.knee] - pos[:, leg.hip], axis=-1)
              + np.linalg.norm(pos[:, leg.ankle] - pos[:, leg.knee], axis=-1))
    own = np.linalg.norm(out[:, leg.ankle] - hip, axis=-1)
    most = np.maximum(own, OWN_REACH * length)                                          # (T,)
    d = ankle - hip
    n = np.linalg.norm(d, axis=-1)
    over = n > most
    if not over.any():
        return ankle, toe
    new = ankle.copy()
    new[over] = hip[over] + d[over] * (most[over] / n[over])[:, None]
    return new, toe + (new - ankle)
