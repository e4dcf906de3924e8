"""The motion clean-up stage: planted feet, a real floor, no jitter — on any Motion with two legs.

``cleanup_motion(motion)`` runs, in order:

1. **jitter removal** (:mod:`pgr2m.cleanup.smoothing`): a zero-phase low-pass on every joint, small fast detail
   (above ``detail_hz``, under ``jitter_floor_m`` / ``root_jitter_floor_m``) shrunk away, bones back to length;
2. **flat-foot heights**: how high the ankle sits above the toe when the foot is flat, measured on the motion's own
   slow, low toe frames (a rig whose ankle is at sole level gets 0): soles, not ankles, go on the floor;
3. **contacts** (:mod:`pgr2m.cleanup.contacts`): sole height, speed and the model's contact channels, with
   hysteresis;
4. **the floor**: under the lowest planted foot (the lowest run's mean sole height); every planted foot stands
   on it, and with ``floor_to_zero`` the motion is moved so that the floor is y = 0;
5. **foot locking** (:mod:`pgr2m.cleanup.foot_lock`): held feet, legs by two-bone IK, the body lowered where a leg
   cannot reach (a model's leg: past its own stretch or ``soft_reach``), a hold let go where it would take the
   body more than ``max_lower_m`` down or carry a model's foot between two holds faster than it moved
   (``crossing_margin``), no foot joint below the floor;
6. ``keep`` frames come out bit-identical, with a smoothstep blend of ``blend_s`` into the cleaned frames.

A motion with no contact at all (a jump's flight, a swim) is returned unchanged; the report says so. Bones are
rigid: each keeps its median length over the input (so a rigid input keeps its lengths exactly), and the result
is put on the motion's rig (:func:`pgr2m.geometry.realise.realise`, after the low-pass and at the end), so
exporters reproduce it exactly. A ground root (joint 0 on the floor, the body travelling under it: a BVH's
``joint_Root``) stays where it is and is the floor; its child's travel is no bone. Rotations, if
the Motion had any, are dropped (they described the old positions). ``CleanupReport`` has the foot measures
(:mod:`pgr2m.evaluation.foot_metrics`) before and after, both relative to the floor found.

Shapes: T frames, J joints, J_f = 4 foot joints (left ankle, left toe, right ankle, right toe).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple

import numpy as np

from pgr2m.cleanup.contacts import ContactConfig, contact_runs, detect_contacts, foot_speeds, split_steps
from pgr2m.cleanup.foot_lock import (
    fade_weights,
    fast_crossings,
    held_offsets,
    place_legs,
    root_offset,
    too_deep,
)
from pgr2m.cleanup.legs import Legs, find_legs
from pgr2m.cleanup.smoothing import bone_lengths, low_pass, remove_jitter, rigid_lengths
from pgr2m.errors import InputError
from pgr2m.evaluation.foot_metrics import FootMeasures, measure_feet
from pgr2m.geometry.realise import realise
from pgr2m.motion import Motion

__all__ = ["CleanupConfig", "CleanupReport", "CleanupResult", "cleanup_motion", "fast_floor_m", "T2M_LEG_M"]

log = logging.getLogger(__name__)

REAL_FAST_FLOOR_M = 0.012   # CleanupConfig.fast_floor_m's value for real feet (docs/cleanup.md, "A real hit")
T2M_LEG_M = 0.826     # thigh + shin of the T2M skeleton: the body size the metre-valued settings are for


@dataclass(frozen=True)
class CleanupConfig:
    """Settings of the clean-up; lengths and speeds are for the T2M body and scale with the leg length."""

    cutoff_hz: float = 5.0                 # jitter low-pass (0: no smoothing at all)
    detail_hz: float = 2.0                 # motion slower than this is kept; faster only where it is large:
    jitter_floor_m: float = 0.006          # the pose's fast detail under this local amplitude is jitter (0: keep)
    root_jitter_floor_m: float = 0.00125   # the body's own (root's) fast detail under this is jitter
    fast_floor_m: float | None = None      # motion above cutoff_hz given back where its local amplitude is over
    #                                        this (None: 12 mm for real feet, as split_steps: a take's hits are the
    #                                        actor's; 0, the plain low-pass, for a model's frame-to-frame noise)
    blend_s: float = 0.2                   # fades at contact starts / ends and into kept frames
    reach: float = 1.0                     # a leg stretches at most this fraction of its length
    soft_reach: float | None = 0.98        # a model's held leg, no further than this or its own stretch (None: reach;
    #                                        docs/cleanup.md, "A model's held leg is not snapped straight")
    max_lower_m: float = 0.05              # a hold that needs the body lower than this is let go (a crouch otherwise)
    crossing_margin: float | None = 1.25   # a model's foot crosses between two holds at most this much faster than
    #                                        the input's did: the holds' ends are let go (None: as the fades join them)
    default_ankle_height_m: float = 0.095  # flat foot, when the motion has no slow, low toe frame to measure it
    max_above_floor_m: float = 0.015       # a planted foot this close above the floor keeps its height (a model's;
    #                                        a real one, own_foot_shape, keeps any height above it)
    ankle_clearance: float = 0.65          # an ankle stays this fraction of its flat-foot height above the floor
    floor_to_zero: bool = True             # move the motion so that its floor is y = 0 (not with ``keep``)
    measure: bool = True                   # foot measures before / after in the report (a third of the time)
    realise: bool = True                   # the output put back on the motion's rig: exports reproduce it exactly
    split_steps: bool | None = None        # end contacts where the input's foot steps (None: without contact channels)
    own_foot_shape: bool | None = None     # a foot held at heel and toe keeps its own shape about the toe, and a
    #                                        held foot its own height over the floor (None: as split_steps: the
    #                                        input's feet are real ones, mocap or a file)
    contacts: ContactConfig = field(default_factory=ContactConfig)


@dataclass(frozen=True)
class CleanupReport:
    """What the clean-up found and did (metres, m/s, m/s²)."""

    found_contact: bool
    contact_frames: int            # frames with at least one foot joint planted
    contact_runs: int              # runs of contact over the four foot joints
    floor_m: float                 # the floor found, in the input's coordinates
    ankle_height_m: float          # the flat-foot ankle height used
    body_lowered_max_m: float      # the largest body offset needed for the legs to reach
    changed_mean_m: float          # mean joint displacement, output vs input (after the floor shift is removed)
    changed_max_m: float
    before: FootMeasures | None    # relative to the floor found (None when not measured)
    after: FootMeasures | None
    note: str = ""

    def summary(self) -> str:
        """Say in one line what the clean-up found and changed (contacts, floor, before → after measures)."""
        if not self.found_contact:
            return f"no foot contact found: the motion is left as it is ({self.note})"
        b, a = self.before, self.after
        tail = f"; {self.note}" if self.note else ""
        if b is None or a is None:
            return (f"{self.contact_runs} foot contacts, a foot planted in {self.contact_frames} frames; floor at "
                    f"{self.floor_m:+.3f} m; "
                    f"joints moved {100 * self.changed_mean_m:.1f} cm on average "
                    f"(max {100 * self.changed_max_m:.1f} cm){tail}")
        return (f"{self.contact_runs} foot contacts, a foot planted in {self.contact_frames} frames; floor at "
                f"{self.floor_m:+.3f} m; "
                f"skating ({_skating_kind(b)}) {_speed(_skating(b))} → {_speed(_skating(a))} m/s; deepest penetration "
                f"{100 * b.penetration_max_m:.1f} → {100 * a.penetration_max_m:.1f} cm; jitter "
                f"{b.jitter_mps2:.2f} → {a.jitter_mps2:.2f} m/s²; joints moved {100 * self.changed_mean_m:.1f} cm "
                f"on average (max {100 * self.changed_max_m:.1f} cm){tail}")

    def as_dict(self) -> dict:
        """Return the report as a JSON-ready dict."""
        return asdict(self)


def _skating(m: FootMeasures) -> float:
    """Return a clip's skating as the issue and the reports summarise it: locomotion's median, in place the mean."""
    return m.skating_median_mps if m.locomotion else m.skating_mean_mps


def _skating_kind(m: FootMeasures) -> str:
    return "median, locomotion" if m.locomotion else "mean, in place"


def _speed(mps: float) -> str:
    """Format a skating speed for the summary: '–' where no foot was in contact to measure one (NaN)."""
    return "–" if np.isnan(mps) else f"{mps:.3f}"


class CleanupResult(NamedTuple):
    """The cleaned motion and the report of what changed."""

    motion: Motion
    report: CleanupReport


def _check(name: str, arr: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray | None:
    if arr is None:
        return None
    arr = np.asarray(arr)
    if arr.shape != shape:
        raise InputError(f"clean-up {name} must have shape {shape} (one row per frame); got {arr.shape}")
    return arr


def _with_travel(lengths: np.ndarray, pos: np.ndarray, moving: tuple[int, ...]) -> np.ndarray:
    """``lengths`` (T, J) with the travelling root children's columns at their distance to the root in ``pos``."""
    if not moving:
        return lengths
    out = np.array(lengths)
    out[:, list(moving)] = np.linalg.norm(pos[:, list(moving)] - pos[:, :1], axis=-1)
    return out


def _ankle_height(pos: np.ndarray, feet: tuple[int, ...], fps: float, scale: float, default: float) -> float:
    """Measure the ankle's height above the toe on frames where a toe is slow and near the lowest toe level."""
    toes = pos[:, [feet[1], feet[3]]]                                    # (T, 2, 3)
    ankles = pos[:, [feet[0], feet[2]]]
    low = np.percentile(toes[..., 1].min(axis=1), 10)
    sel = (toes[..., 1] < low + 0.03 * scale) & (foot_speeds(toes, fps) < 0.2 * scale)
    if sel.sum() < 3:
        return default * scale
    return float(np.clip(np.median((ankles[..., 1] - toes[..., 1])[sel]), 0.0, 0.15 * scale))


def _body_under_ground_root(pos: np.ndarray, parents: Sequence[int], legs: Legs) -> int:
    """Return the body's own root (``Hips``) when joint 0 is a ground root, else 0.

    A ground root (a BVH's ``joint_Root``) is no higher than the feet ever are, and the joint both legs hang from
    is below it but not it; the body travels under it as the translation of the root's child above the legs."""
    hip_parent = parents[legs.left.hip]
    if hip_parent <= 0 or parents[legs.right.hip] != hip_parent:
        return 0
    feet = list(legs.feet)
    if pos[:, 0, 1].max() > pos[:, feet, 1].min() + 1e-3:
        return 0
    j = hip_parent
    while parents[j] > 0:
        j = parents[j]
    return j if parents[j] == 0 else 0


def _ground_level(pos: np.ndarray, moving: tuple[int, ...]) -> float | None:
    """Return the floor a rig states itself: the height of a ground root that keeps one height.

    None otherwise: the floor is then found from the feet."""
    if not moving:
        return None
    y = pos[:, 0, 1]
    if np.ptp(y) > 1e-3:
        return None
    return float(np.median(y))


def _toe_height(pos: np.ndarray, feet: tuple[int, ...], fps: float, scale: float, ground: float) -> float:
    """Measure how high the toe joints sit above a stated floor when the foot is flat.

    A rig's toe joint may be at the ball of the foot, above the sole: per toe, the 10th percentile of the heights
    of its slow frames near its lowest level (a dancer stands on the balls of the feet for much of a take: the
    median put the flat foot 0.7 cm above the file's, and every lower toe was raised to it); the lower toe's
    (the other stands up to ``max_above_floor_m`` higher)."""
    toes = pos[:, [feet[1], feet[3]]]                                    # (T, 2, 3)
    h = toes[..., 1] - ground
    slow = foot_speeds(toes, fps) < 0.2 * scale
    levels = []
    for k in range(2):
        sel = slow[:, k] & (h[:, k] < np.percentile(h[:, k], 10) + 0.03 * scale)
        if sel.sum() >= 3:
            levels.append(float(np.percentile(h[sel, k], 10)))
    return float(np.clip(min(levels), 0.0, 0.1 * scale)) if levels else 0.0


def _on_rig(pos: np.ndarray, motion: Motion, rest_frames: np.ndarray | None = None) -> tuple[np.ndarray, str | None]:
    """Put ``pos`` on the motion's rig (:func:`~pgr2m.geometry.realise.realise`); return it and None.

    Where the rig fit refuses it (a zero-length bone: two joints that coincide), return ``pos`` as it is and the
    fit's reason."""
    try:
        return realise(pos, motion.parents, motion.joint_names, motion.fps, rest_frames=rest_frames), None
    except InputError as exc:
        return pos, str(exc)


def _untouched(motion: Motion, note: str, before: FootMeasures | None) -> CleanupResult:
    log.info("clean-up: %s", note)
    return CleanupResult(motion, CleanupReport(False, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, before, before, note))


MAX_LET_GO_PASSES = 8   # holds let go and the rest held again at most this often


def _held(foot: np.ndarray, planted: np.ndarray, floor: float, flat: np.ndarray, blend: int, above: float,
          pos: np.ndarray, legs: Legs, reach: float, soft: float | None, max_lower: float, fps: float,
          crossing: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Hold the planted feet (:func:`held_offsets`), letting go where a hold would take the body down too far.

    A contact whose held place is farther than the leg reaches needs the body lowered; a model's foot that skates
    far while its contact channels call it planted (a backward walk's) needed 22 cm: a crouch. Where a leg's hold
    needs more than ``max_lower`` (metres), its planted frames within ``blend`` frames of it are let go (the foot
    moves as the input's there) and the rest of the contact is held again, at its own mean place. With
    ``crossing`` (a model's feet), two holds of a joint whose fades join them faster than the input foot moved
    there (:func:`~pgr2m.cleanup.foot_lock.fast_crossings`) lose a frame at each end per pass, until the foot
    crosses no faster than ``crossing`` × the input's. Returns the planted mask (T, J_f) left, the offsets and
    weights, and a note saying what was let go for the body ("" if nothing)."""
    planted = planted.copy()
    offsets, weights = held_offsets(foot, planted, floor, flat, blend, above)
    freed = np.zeros(planted.shape[0], dtype=bool)
    for _ in range(MAX_LET_GO_PASSES):
        ankles = foot[:, [0, 2]] + offsets[:, [0, 2]]                   # (T, 2, 3) held ankles
        deep = too_deep(pos, legs, ankles, weights[:, [0, 2]], reach, soft, max_lower)           # (T, 2)
        fast = (fast_crossings(foot, planted, offsets, fps, blend, crossing) if crossing is not None
                else np.zeros_like(planted))
        changed = bool(fast.any())
        planted &= ~fast
        for s in range(2):
            near = fade_weights(deep[:, s], blend) > 0                  # the deep frames and blend frames around
            hit = near & planted[:, 2 * s: 2 * s + 2].any(axis=1)
            if hit.any():
                planted[hit, 2 * s: 2 * s + 2] = False
                freed |= hit
                changed = True
        if not changed:
            break
        offsets, weights = held_offsets(foot, planted, floor, flat, blend, above)
    if not freed.any():
        return planted, offsets, weights, ""
    note = (f"a foot let go over {int(freed.sum())} frames where holding it would have taken the body more than "
            f"{100 * max_lower:.0f} cm down (it slid as the input's)")
    log.info("clean-up: %s", note)
    return planted, offsets, weights, note


def fast_floor_m(config: CleanupConfig, contact_channels: bool) -> float:
    """Return the fast floor the stage uses (metres, T2M body): ``config.fast_floor_m`` unless None.

    None: :data:`REAL_FAST_FLOOR_M` for real feet (``split_steps``, or without the model's contact channels), 0
    for a model's."""
    if config.fast_floor_m is not None:
        return config.fast_floor_m
    real = not contact_channels if config.split_steps is None else config.split_steps
    return REAL_FAST_FLOOR_M if real else 0.0


def cleanup_motion(motion: Motion, config: CleanupConfig = CleanupConfig(), *, contacts: np.ndarray | None = None,
                   keep: np.ndarray | None = None) -> CleanupResult:
    """Clean ``motion`` up: planted feet, a floor, no jitter, rigid bones.

    ``contacts`` (T, 4): the model's foot-contact channels (left ankle, left toe, right ankle, right toe;
    probabilities or 0/1); ``keep`` (T,) bool: frames returned bit-identical to the input."""
    legs = find_legs(motion.joint_names, motion.parents)
    pelvis = max(motion.parents[legs.left.hip], 0)              # the thighs' parent: its travel is the body's
    feet = legs.feet
    t = motion.num_frames
    channels = _check("contacts", contacts, (t, 4))
    keep = _check("keep", keep, (t,))
    keep = None if keep is None else keep.astype(bool)
    if t < 4:
        return _untouched(motion, f"too short to clean up ({t} frames)", None)
    if keep is not None and keep.all():
        return _untouched(motion, "every frame is kept", None)
    fps = motion.fps
    src = motion.positions.astype(np.float64)                            # (T, J, 3)
    # rigid bones: each bone's median length over the clip (a rigid input keeps its lengths exactly) — but a
    # ground root's travelling children (a BVH's joint_Root on the floor, Hips moving) are no bones: they keep
    # their own distance to it, and the body's own motion is theirs
    body_root = _body_under_ground_root(src, motion.parents, legs)
    moving = (body_root,) if body_root else ()
    lengths = np.broadcast_to(np.median(bone_lengths(src, motion.parents), axis=0), src.shape[:2])   # (T, J)
    leg_len = float(lengths[0, [legs.left.knee, legs.left.ankle, legs.right.knee, legs.right.ankle]].sum() / 2)
    scale = leg_len / T2M_LEG_M

    split = channels is None if config.split_steps is None else config.split_steps
    fast_floor = fast_floor_m(config, channels is not None)
    calm = remove_jitter(src, fps, config.cutoff_hz, config.detail_hz, config.jitter_floor_m * scale,
                         config.root_jitter_floor_m * scale, root=body_root, fast_floor_m=fast_floor * scale)
    if body_root:                               # the ground root: its own path, low-passed alone
        calm[:, 0] = low_pass(src[:, :1], fps, config.cutoff_hz)[:, 0]
    smooth = rigid_lengths(calm, motion.parents, _with_travel(lengths, calm, moving))
    no_rig = None
    if config.realise:      # per-joint smoothing bends a rig's joint groups (hips and spine, neck and collars)
        smooth, no_rig = _on_rig(smooth, motion)
        smooth = smooth.astype(np.float64)
    ankle_h = _ankle_height(smooth, feet, fps, scale, config.default_ankle_height_m)
    ground = _ground_level(src, moving)
    toe_h = 0.0 if ground is None else _toe_height(smooth, feet, fps, scale, ground)
    flat = np.array([ankle_h + toe_h, toe_h, ankle_h + toe_h, toe_h])   # (J_f,) flat-foot heights
    clearance = flat * np.array([config.ankle_clearance, 1.0, config.ankle_clearance, 1.0])
    foot = smooth[:, list(feet)]                                        # (T, J_f, 3)
    sole = foot[..., 1] - flat                                          # (T, J_f)
    guess = float(np.percentile(sole.min(axis=1), 10))
    planted = detect_contacts(sole - guess, foot_speeds(foot, fps), config.contacts, channels, scale)
    if split:                   # mocap: where its feet stand still and step (not a model's planted, skating feet)
        given = src[:, list(feet)]              # the input's own: the low-pass moves a still foot a little
        planted = split_steps(planted, given, foot_speeds(given, fps), config.contacts, scale, fps)
    before_floor = guess
    if not planted.any():
        return _untouched(motion, "no frame has a foot near the floor and still",
                          measure_feet(src, fps, feet, floor=before_floor, root=pelvis) if config.measure else None)
    runs = [(j, a, b) for j in range(4) for a, b in contact_runs(planted[:, j])]
    floor = ground if ground is not None else min(float(sole[a:b, j].mean()) for j, a, b in runs)
    blend = max(1, int(round(config.blend_s * fps)))
    own = split if config.own_foot_shape is None else config.own_foot_shape
    # a real foot held above the floor stands there (on the tips of its toes, say); a model's is brought down
    above = np.inf if own else config.max_above_floor_m * scale
    # a model's held leg is not stretched straighter than its own or soft_reach: the body comes down instead (a
    # real one's hold is pulled towards its hip, place_legs)
    soft = None if own else config.soft_reach
    planted, offsets, weights, let_go = _held(foot, planted, floor, flat, blend, above, smooth, legs, config.reach,
                                              soft, config.max_lower_m * scale, fps,
                                              None if own else config.crossing_margin)
    runs = [(j, a, b) for j in range(4) for a, b in contact_runs(planted[:, j])]
    ankles = foot[:, [0, 2]] + offsets[:, [0, 2]]                       # (T, 2, 3) held ankles
    body = root_offset(smooth, legs, ankles, weights[:, [0, 2]], config.reach, blend, soft)
    out = place_legs(smooth, legs, offsets, weights, body, floor, clearance, ground_root=bool(moving), own_shape=own,
                     fps=fps)

    shift = floor if (config.floor_to_zero and keep is None) else 0.0
    out[..., 1] -= shift
    if keep is not None:
        w = 1.0 - fade_weights(keep, blend)                             # 0 on kept frames
        mixed = src + w[:, None, None] * (out - src)
        between = (w > 0) & (w < 1)
        out = (rigid_lengths(mixed, motion.parents, _with_travel(lengths, mixed, moving), frames=between)
               if between.any() else mixed)
    result = out.astype(np.float32)
    if config.realise and no_rig is None:   # and the blends into kept frames: the output is the rig's (exports
        rest = keep if keep is not None and keep.sum() >= 2 else None     # reproduce it)
        result, no_rig = _on_rig(result, motion, rest)
    if keep is not None:
        result[keep] = motion.positions[keep]
    moved = np.linalg.norm(result.astype(np.float64) - src - np.array([0.0, -shift, 0.0]), axis=-1)
    report = CleanupReport(
        found_contact=True, contact_frames=int(planted.any(axis=1).sum()), contact_runs=len(runs),
        floor_m=floor, ankle_height_m=ankle_h, body_lowered_max_m=float(np.abs(body).max()),
        changed_mean_m=float(moved.mean()), changed_max_m=float(moved.max()),
        before=measure_feet(src, fps, feet, floor=floor, root=pelvis) if config.measure else None,
        after=measure_feet(result, fps, feet, floor=floor - shift, root=pelvis) if config.measure else None,
        note="; ".join(n for n in (let_go, "" if no_rig is None else
                                   f"the result is not a rig's, and exporters will refuse it too: {no_rig}") if n))
    if no_rig is not None:
        log.warning("clean-up: %s", report.note)
    meta = {**motion.metadata, "cleanup": {"floor_m": floor, "floor_shift_m": shift, "contact_runs": len(runs),
                                           "contact_frames": report.contact_frames}}
    return CleanupResult(replace(motion, positions=result, rotations=None, metadata=meta), report)
