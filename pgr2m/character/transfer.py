"""Motion transfer: a HumanML3D motion's joint rotations onto a character's own skeleton and bone lengths.

For every frame, each mapped character joint is turned so that its bone points where the motion's bone points:

* the pelvis and the spine joints (and the neck) take a full frame — the bone's direction plus the body's
  left-right axis (across the hips for the pelvis, blending to across the shoulders up the spine) — measured on
  the motion and on the character's rest pose alike, so any rest pose (T-pose, A-pose, a bind pose with rotated
  joints) is aligned by construction: ``D = F_motion(t) · F_character_rest⁻¹``;
* limb joints (collars, upper arms, elbows, hips, knees, ankles) take the shortest turn from where their parent
  carried their rest bone to the motion's bone direction (their twist is the parent's: no flips);
* with ``foot_ik`` the legs are solved as two-bone chains (the knee bending in the motion's knee plane) so that
  the ankles follow the motion's ankles scaled by leg length: planted feet stay planted on a character with
  other thigh/shin proportions or hip width;
* joints without a T2M counterpart (fingers, twist bones, props, extra spine joints) and the T2M leaves (head,
  wrists, toes) keep their rest rotation relative to their parent.

The root path is the motion's scaled by ``leg length (character) / leg length (motion)`` (hip→knee→ankle): the
character's mid-hip point follows the motion's scaled mid-hip point. The pelvis carries that travel; the joints
above it (a BVH's ``joint_Root``, Unreal's ``root``) stay at rest and do not rotate — the writers' root motion
``ground`` moves the skeleton root along the floor under the pelvis instead (Unreal's root motion).

Results are world delta rotations ``D`` (rotation from the rest pose, per joint) and world positions; the
writers turn them into the local rotations of each format (:mod:`.writers`). Shapes: T frames, J character
joints; quaternions (w, x, y, z).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch

from pgr2m.character.feet import FlatFoot, flat_foot, leg_two_bone, toes_off_floor
from pgr2m.character.mapping import JointMap, map_joints
from pgr2m.character.own_pose import file_turns, pose_deltas, same_bones
from pgr2m.character.rest_pose import moved, placement, standing_rest
from pgr2m.character.skeleton import Character
from pgr2m.errors import InputError
from pgr2m.exporters.presets import RETARGET_STARTS
from pgr2m.geometry.rotations import matrix_to_quat, qbetween, qfix, qinv, qmul, qrot
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion

__all__ = ["RetargetConfig", "RETARGET_STARTS", "Retargeted", "retarget", "leg_length"]

log = logging.getLogger(__name__)

SPINE = ("spine1", "spine2", "spine3", "neck", "head")
ARM = ("collar", "shoulder", "elbow", "wrist")
LEG = ("hip", "knee", "ankle", "foot")
TOELESS_PITCH_DEG = -40.0  # a toeless foot's ankle → ball where no flat foot was measured (HumanML3D's ~40° down)
FLAT_FOOT_MAX_LIFT = 0.08  # m (× the leg-length scale): a larger height offset is not made (a rest pose off the floor)
_ACROSS_W = {"pelvis": 0.0, "spine1": 1 / 3, "spine2": 2 / 3, "spine3": 1.0, "neck": 1.0}  # hips → shoulders


@dataclass(frozen=True)
class RetargetConfig:
    """Options of the transfer: leg IK onto the scaled ankle paths, and the root-path scale."""

    foot_ik: bool = True  # two-bone leg IK onto the motion's scaled ankle paths
    scale: float | None = None  # root-path scale; None: leg length ratio
    # where the motion's foot stands flat, the character's stands as its own does (body height, foot pitch, the
    # ball on its floor); off: the feet as the motion has them (a motion made on this very skeleton: an edit of a
    # take written back onto it, pgr2m.character.own_pose.onto_take)
    stand_feet: bool = True
    # where the motion starts: "character" — its first frame's pelvis over the character's skeleton root (its
    # pelvis when that is the root), along the floor, the heading as the motion has it; "motion" — where the
    # motion has it, scaled about the origin (a take captured 4.3 m from the volume's centre started there × the
    # scale, away from the character; a generated motion starts at the origin either way)
    start: str = "character"

    def __post_init__(self) -> None:
        if self.start not in RETARGET_STARTS:
            raise InputError(f"retarget start {self.start!r}: expected one of {', '.join(RETARGET_STARTS)}")


class Retargeted(NamedTuple):
    """A motion transferred onto a character: per-joint world rotations from rest, positions, scale.

    The pelvis carries the travel; the joints above it stay at rest (the writers' root motion ``ground`` moves a
    root above it along the floor instead: :func:`pgr2m.character.writers.retarget_rig`)."""

    character: Character
    joint_map: JointMap
    world_delta: np.ndarray  # (T, J, 4) rotation of each joint from its rest orientation, world frame
    positions: np.ndarray  # (T, J, 3) world positions, metres, Y up
    fps: float
    scale: float  # the root-path scale used (character leg / motion leg)
    metadata: dict[str, Any]  # the motion's, for provenance

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.positions.shape[0])

    def local_rotations(self) -> np.ndarray:
        """(T, J, 4) local rotations for a rest pose with identity world rotations (BVH): D_parent⁻¹ · D."""
        d = torch.from_numpy(self.world_delta)
        out = d.clone()
        for c, p in enumerate(self.character.parents):
            if p >= 0:
                out[:, c] = qmul(qinv(d[:, p]), d[:, c])
        return qfix(out).numpy()


def _t2m(name: str) -> int:
    return T2M.joint_names.index(name)


def leg_length(pos: np.ndarray, idx: dict[str, int]) -> float:
    """Mean over both legs of |hip−knee| + |knee−ankle| for positions (…, J, 3) (median over frames)."""
    total = []
    for s in ("left", "right"):
        h, k, a = (pos[..., idx[f"{s}_{n}"], :] for n in ("hip", "knee", "ankle"))
        total.append(np.linalg.norm(h - k, axis=-1) + np.linalg.norm(k - a, axis=-1))
    return float(np.median(np.mean(total, axis=0)))


#: a foot's aim steeper than this share of its length along the floor leans on its carried heading (below) …
STEEP_SHARE = 0.5
#: … where its pitch was raised (in full from this many degrees up) to keep the ball off the floor
RAISED_FULL_DEG = 10.0


def _heading(want: torch.Tensor, carried: torch.Tensor, raised: torch.Tensor) -> torch.Tensor:
    """Return the unit direction along the floor (T, 2: x, z) a foot aimed along ``want`` (T, 3) points.

    Its own level part, where that is long enough to mean a direction; where ``want`` is near vertical (a foot
    before toe-off, the ball's target under the ankle) the level part is a few millimetres that swing anywhere, and
    where the foot's pitch is then raised to keep its ball off the floor (``raised`` (T,) 0–1) the foot swung round
    (80° in a frame without the leg IK, an audit). There the foot's heading as its shin carries it (``carried``
    (T, 3)) is leant on: in full at vertical, not at all from :data:`STEEP_SHARE` of its length along the floor.
    (A pitch not raised keeps ``want`` itself, whatever its level part.)"""
    level = want[:, [0, 2]]
    length = want.norm(dim=-1).clamp_min(1e-9)
    share = level.norm(dim=-1) / length
    lean = ((1.0 - share / STEEP_SHARE).clamp(0.0, 1.0) * raised * length)[:, None]
    own = carried[:, [0, 2]]
    own = own / own.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    out = level + lean * own
    return out / out.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def _frame(primary: torch.Tensor, across: torch.Tensor) -> torch.Tensor:
    """(…, 3, 3) rotation with columns x = across (orthogonalised), y = primary, z = x × y."""
    y = primary / primary.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    x = across - (across * y).sum(-1, keepdim=True) * y
    x = x / x.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    z = torch.cross(x, y, dim=-1)
    return torch.stack((x, y, z), dim=-1)


def _on_own_skeleton(motion: Motion, character: Character, joint_map: JointMap | None) -> Retargeted | None:
    """Return the motion posed exactly on ``character`` where it is on the character's own joints; else None.

    That is a take put back on its own file (``pgr2m cleanup take.bvh``, then ``export --character take.bvh``):
    the same joint names and parents, and the same bone lengths (:func:`.own_pose.same_bones`). Each joint is then
    turned so that its children are where the motion has them (:func:`.own_pose.pose_deltas`), so that every
    joint from the pelvis down is the motion's; no scale, no leg IK, the character's own rest pose (a BVH written
    back keeps the file's joint OFFSETs). The joints above the pelvis stay at rest, as the writers' root motion
    expects."""
    if (tuple(motion.joint_names) != tuple(character.joint_names)
            or tuple(motion.parents) != tuple(character.parents)):
        return None
    jm = joint_map or map_joints(character)
    cmap = jm.mapped()
    if "pelvis" not in cmap:
        return None
    pos = motion.positions.astype(np.float64)                                          # (T, J, 3)
    pel = cmap["pelvis"]
    if not same_bones(character, pos, pel):
        return None
    world = pos.copy()
    for k in character.ancestors(pel):
        world[:, k] = character.rest_positions[k]
    shown = (motion.metadata.get("on_take") or {}).get("take_time")                  # an edit that re-timed it
    times = None if shown is None else np.array([np.nan if x is None else x for x in shown], dtype=np.float64)
    d = pose_deltas(character, pos, pel, file_turns(character, pos.shape[0], times))  # the file's twists, leaves
    d = qfix(torch.from_numpy(d)).numpy()
    return Retargeted(character, jm, d, world, float(motion.fps), 1.0, dict(motion.metadata))


def retarget(
    motion: Motion, character: Character, joint_map: JointMap | None = None, config: RetargetConfig = RetargetConfig()
) -> Retargeted:
    """Transfer ``motion`` onto ``character``; see the module docstring.

    Where the file places its character (:func:`.rest_pose.placement`: a glTF armature node or a USD Skeleton prim
    moved or turned about the vertical), the motion is made in that place: it starts where the character stands and
    goes the way it faces, as the animation plays under a moved armature object in Blender (before, the body left
    it for the world's origin and turned to +Z)."""
    own = _on_own_skeleton(motion, character, joint_map)
    if own is not None:
        return own
    placed = placement(character)
    if placed is None:
        return _retarget(motion, character, joint_map, config)
    turn, move = placed
    local = _retarget(motion, moved(character, turn.T, -move @ turn), joint_map, config)     # in the placement
    q = torch.from_numpy(np.broadcast_to(matrix_to_quat(torch.from_numpy(turn)).numpy(),
                                         local.world_delta.shape).copy())
    delta = qmul(qmul(q, torch.from_numpy(local.world_delta)), qinv(q))
    rest = moved(local.character, turn, move)
    return local._replace(character=rest, world_delta=qfix(delta).numpy(), positions=local.positions @ turn.T + move)


def _retarget(
    motion: Motion, character: Character, joint_map: JointMap | None = None, config: RetargetConfig = RetargetConfig()
) -> Retargeted:
    """Transfer ``motion`` onto ``character`` in the world's frame (:func:`retarget` places it).

    The motion is on HumanML3D's 22 joints, in any order (a BVH the exporter wrote), or on a rig of a known
    import profile (a Bandai Namco, CMU or Mixamo BVH), which is first put on them by joint names
    (:func:`pgr2m.data.motion_io.to_t2m`)."""
    if tuple(motion.joint_names) != T2M.joint_names:
        from pgr2m.data.motion_io import to_t2m

        given = motion.num_joints
        motion = to_t2m(motion, str(motion.metadata.get("source", "motion")))
        if "retargeted_from" in motion.metadata:
            log.info("retarget: the %d-joint motion was put on HumanML3D's 22 joints by joint names (%s) first",
                     given, motion.metadata["retargeted_from"])
    jm = joint_map or map_joints(character)
    cmap = jm.mapped()
    ch, from_frames = standing_rest(character, cmap)
    inv = {c: n for n, c in cmap.items()}
    src = torch.from_numpy(motion.positions.astype(np.float64))  # (T, 22, 3)
    t = src.shape[0]
    rest = torch.from_numpy(ch.rest_positions.astype(np.float64))  # (J, 3)
    t2m_idx = {n: i for i, n in enumerate(T2M.joint_names)}
    s = config.scale or leg_length(ch.rest_positions, cmap) / leg_length(motion.positions.astype(np.float64), t2m_idx)
    if not (np.isfinite(s) and s > 0):
        raise InputError(f"character {ch.name!r}: cannot measure its leg length (zero-length hip/knee/ankle bones)")
    if config.start == "character":   # the first frame's pelvis over the character's root, along the floor
        root = next((k for k in ch.ancestors(cmap["pelvis"]) if ch.parents[k] < 0), cmap["pelvis"])
        shift = (ch.rest_positions[root] / s - motion.positions[0, t2m_idx["pelvis"]]) * np.array([1.0, 0.0, 1.0])
        src = src + torch.from_numpy(shift)

    def sp(name):  # source positions (T, 3)
        return src[:, t2m_idx[name]]

    def rp(name):  # character rest position (3,)
        return rest[cmap[name]]

    def chain_next(name: str) -> str | None:
        for chain, prefix in ((SPINE, ""), (ARM, "left_"), (ARM, "right_"), (LEG, "left_"), (LEG, "right_")):
            full = tuple(prefix + c for c in chain)
            if name in full:
                for nxt in full[full.index(name) + 1 :]:
                    if nxt in cmap:
                        return nxt
                return None
        return None

    def across(pos_fn, w: float):
        hips = pos_fn("left_hip") - pos_fn("right_hip")
        sh = pos_fn("left_shoulder") - pos_fn("right_shoulder")
        hips = hips / hips.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        sh = sh / sh.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        return (1 - w) * hips + w * sh

    ident = torch.zeros(t, 4, dtype=torch.float64)
    ident[:, 0] = 1.0
    j_count = ch.num_joints
    delta: list[torch.Tensor | None] = [None] * j_count
    pos: list[torch.Tensor | None] = [None] * j_count
    pelvis = cmap["pelvis"]
    above = ch.ancestors(pelvis)
    # pelvis: full frame (up to the first mapped spine/neck joint, across the hips)
    up_name = next(n for n in SPINE if n in cmap)
    f_src = _frame(sp(up_name) - sp("pelvis"), across(sp, 0.0))
    f_rest = _frame(rp(up_name) - rp("pelvis"), across(rp, 0.0))
    d_pelvis = matrix_to_quat(f_src @ f_rest.transpose(-1, -2))
    rest_ahead = f_rest[:, 2] * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)  # the rest body's facing, level
    rest_ahead = rest_ahead / rest_ahead.norm().clamp_min(1e-9)
    # the feet: where the motion's foot stands flat, the character's stands as in its rest pose — the ankle at its
    # own height (the whole body moved up or down by the difference, so the legs keep the motion's shape) and the
    # foot at its own pitch (the motion's ankle → toe line is ~40° down with the toe joint on the floor; a rig's
    # ankle → ball ~25°, the ball above it: copied as they are, the toes went 2–3 cm into the floor and the heel
    # rose)
    lift: dict[str, float] = {}
    aim: dict[str, tuple[FlatFoot, np.ndarray, np.ndarray]] = {}
    # a foot with no toe joint on the character (its ankle is its end) turns with the motion's foot whatever the
    # calibration finds: its flat foot where one was measured (None: a toe joint's typical pitch, no floor)
    toeless: dict[str, FlatFoot | None] = {sd: None for sd in ("left", "right") if f"{sd}_foot" not in cmap}
    for side in ("left", "right") if config.stand_feet else ():
        flat = flat_foot(motion.positions, t2m_idx[f"{side}_ankle"], t2m_idx[f"{side}_foot"], motion.fps)
        if flat is None or not (flat.ankle_m > 0.02 and -70.0 < flat.pitch_deg < -5.0):
            continue                    # no flat frame, or not a foot's (a procedural skeleton's lies on the floor)
        a_c = ch.rest_positions[cmap[f"{side}_ankle"]]
        b_c = ch.rest_positions[cmap[f"{side}_foot"]] if f"{side}_foot" in cmap else None
        own = (flat_foot(ch.poses, cmap[f"{side}_ankle"], cmap[f"{side}_foot"], ch.poses_fps)
               if from_frames and b_c is not None and ch.poses is not None and ch.poses_fps > 0 else None)
        if own is not None:
            # a rest pose that is a frame of a take: the character's flat foot is the take's own, over its flat
            # frames, as the motion's is measured (one frame's foot may be mid-roll: a take put back on its own
            # skeleton then stood millimetres to centimetres off); the direction along the floor stays the rest's
            ahead = (b_c - a_c) * np.array([1.0, 0.0, 1.0])
            ahead = ahead / max(float(np.linalg.norm(ahead)), 1e-9)
            a_c = np.array([a_c[0], own.ankle_m, a_c[2]])
            b_c = a_c + ahead * own.reach_m + np.array([0.0, own.toe_m - own.ankle_m, 0.0])
        lift[side] = float(a_c[1]) - s * flat.ankle_m
        if b_c is not None:
            aim[side] = (flat, a_c, b_c)
        else:
            toeless[side] = flat
    drop = float(np.mean(list(lift.values()))) if lift else 0.0
    if abs(drop) > FLAT_FOOT_MAX_LIFT * s:
        log.info("retarget: the motion's flat feet and the character's rest pose are %.1f cm apart in height; "
                 "the feet are transferred as the motion has them", 100 * drop)
        drop, aim = 0.0, {}
        toeless = dict.fromkeys(toeless)
    up = torch.tensor([0.0, drop, 0.0], dtype=torch.float64)
    # each calibrated foot: its ball follows the motion's toe (scaled, the body's drop, raised to the rest ball's
    # height on the flat frames) and its ankle stands off the ball along the motion's toe → ankle line turned by
    # the pitch difference, at the rest foot's length — so a planted toe stays where it stands as the heel rises
    # about it (a constant turn of the foot about the ankle slid the ball 10–16 mm within a contact, an audit)
    balls: dict[str, torch.Tensor] = {}
    ankles: dict[str, torch.Tensor] = {}
    for side, (flat, a_c, b_c) in aim.items():
        toe_src, ank_src = sp(f"{side}_foot"), sp(f"{side}_ankle")
        ball = s * toe_src + up + torch.tensor([0.0, float(b_c[1]) - s * flat.toe_m - drop, 0.0],
                                               dtype=torch.float64)
        ball[:, 1] = ball[:, 1].clamp_min(float(b_c[1]))                  # never under its rest height
        u = ank_src - toe_src                                                          # (T, 3) toe → ankle
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        # turned about the ankle's hinge (across the shin and the foot; the body's across where they line up)
        hinge = torch.cross(sp(f"{side}_knee") - ank_src, u, dim=-1)
        weak = hinge.norm(dim=-1) < 1e-3
        hinge[weak] = (sp("left_hip") - sp("right_hip"))[weak]
        hinge = hinge / hinge.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        rest_rise = float(np.arctan2(a_c[1] - b_c[1], np.hypot(a_c[0] - b_c[0], a_c[2] - b_c[2])))
        turn = rest_rise - float(np.radians(-flat.pitch_deg))                           # rad, < 0: flatter
        flat_frames = torch.from_numpy(flat.frames)

        def turned(angle: float, u=u, hinge=hinge) -> torch.Tensor:
            q = torch.cat((torch.full((t, 1), np.cos(angle / 2), dtype=torch.float64), hinge * np.sin(angle / 2)), -1)
            return qrot(q, u)

        # the sense that brings the flat frames' rise to the rest foot's
        cands = [turned(turn), turned(-turn)]
        errs = [float((torch.asin(v[flat_frames, 1].clamp(-1, 1)) - rest_rise).abs().median()) for v in cands]
        length = float(np.linalg.norm(a_c - b_c))
        ankles[side] = ball + length * cands[int(np.argmin(errs))]          # about the planted ball
        balls[side] = ball
    mid_src = 0.5 * (sp("left_hip") + sp("right_hip"))
    mid_rest = 0.5 * (rp("left_hip") + rp("right_hip"))
    p_pelvis = s * mid_src + up - qrot(d_pelvis, (mid_rest - rest[pelvis]).expand(t, 3))
    forward = qrot(d_pelvis, f_rest[:, 2].expand(t, 3))  # the character's facing (rest frame's z) over time
    for k in above:                   # at rest: the pelvis carries the travel (the default root motion, "hips")
        delta[k] = ident
        pos[k] = rest[k].expand(t, 3).clone()
    delta[pelvis], pos[pelvis] = d_pelvis, p_pelvis
    leg_dirs: dict[str, torch.Tensor] = {}  # knee joint name → its IK'd bone direction
    for c in range(j_count):
        if delta[c] is not None:
            continue
        p = ch.parents[c]
        if p < 0:  # a second root: stays at rest
            delta[c], pos[c] = ident, rest[c].expand(t, 3).clone()
            continue
        dp = delta[p]
        pos[c] = pos[p] + qrot(dp, (rest[c] - rest[p]).expand(t, 3))
        name = inv.get(c)
        nxt = chain_next(name) if name else None
        if name in ("left_foot", "right_foot") and nxt is None and name.split("_")[0] in aim:
            # the toes, where the feet stand as the character's: bent up off the floor, not into it
            delta[c] = toes_off_floor(dp, pos[c], rest, c, cmap[name.replace("foot", "ankle")], ch.children(c),
                                       motion.fps)
            continue
        if nxt is None and name in (f"{sd}_ankle" for sd in toeless):
            # no toe joint: the foot turns as the motion's (ankle → toe) does, standing as at rest where the motion
            # stands flat — left at rest on its shin, its toes swung with the shin and slid 45 mm a frame (an audit)
            # Its ball — taken the motion's ankle → toe (scaled) out along that line — never lower than it is when
            # the foot stands flat: the foot pitches up about the ankle until it is there (as a toe joint's foot).
            flat = toeless[name.split("_")[0]]
            rest_pitch = np.radians(TOELESS_PITCH_DEG if flat is None else flat.pitch_deg)
            v_rest = rest_ahead * np.cos(rest_pitch) + torch.tensor([0.0, np.sin(rest_pitch), 0.0],
                                                                    dtype=torch.float64)   # (3,) as it stands flat
            want = sp(name.replace("ankle", "foot")) - sp(name)
            flat_len = want[:, [0, 2]].norm(dim=-1).clamp_min(1e-9)
            pitch = torch.atan2(want[:, 1], flat_len)
            if flat is not None:
                ball = s * float(np.hypot(flat.reach_m, flat.ankle_m - flat.toe_m))
                ball_y = float(rest[c, 1]) + ball * np.sin(rest_pitch)           # the ball's height, standing flat
                pitch = torch.maximum(pitch, torch.asin(((ball_y - pos[c][:, 1]) / ball).clamp(-1.0, 1.0)))
            horiz = want[:, [0, 2]] / flat_len[:, None]
            want = torch.stack((horiz[:, 0] * torch.cos(pitch), torch.sin(pitch), horiz[:, 1] * torch.cos(pitch)), -1)
            delta[c] = qmul(qbetween(qrot(dp, v_rest.expand(t, 3)), want), dp)
            continue
        if name is None or nxt is None:
            delta[c] = dp  # unmapped, or a T2M leaf (head, wrists): rest pose relative to the parent
            continue
        if name in _ACROSS_W:  # spine joints and neck: full frame
            w = _ACROSS_W[name]
            f_src = _frame(sp(nxt) - sp(name), across(sp, w))
            f_rest = _frame(rp(nxt) - rp(name), across(rp, w))
            delta[c] = matrix_to_quat(f_src @ f_rest.transpose(-1, -2))
            continue
        want = sp(nxt) - sp(name)
        side = name.split("_")[0]
        if config.foot_ik and name == f"{side}_hip" and nxt == f"{side}_knee" and f"{side}_ankle" in cmap:
            l1 = float((rp(f"{side}_knee") - rp(name)).norm())
            l2 = float((rp(f"{side}_ankle") - rp(f"{side}_knee")).norm())
            h_src, k_src, a_src = sp(name), sp(f"{side}_knee"), sp(f"{side}_ankle")
            # the motion's knee plane; a nearly straight leg falls back on the body's forward direction
            pole = k_src - 0.5 * (h_src + a_src) + 0.01 * forward
            own = (a_src - h_src).norm(dim=-1) / ((k_src - h_src).norm(dim=-1) + (a_src - k_src).norm(dim=-1)
                                                 ).clamp_min(1e-9)
            knee, ankle = leg_two_bone(pos[c], ankles[side] if side in ankles else s * a_src + up, pole, l1, l2, own)
            want = knee - pos[c]
            leg_dirs[f"{side}_knee"] = ankle - knee
        elif name in leg_dirs:
            want = leg_dirs[name]
        elif name == f"{side}_ankle" and nxt == f"{side}_foot" and side in aim:
            want = balls[side] - pos[c]            # the foot points at its ball, placed above from the motion's toe
            # and the ball never under its rest height: where it would be (a steep foot before toe-off, the
            # toe's target nearer than the foot is long), the foot pitches up about the ankle until it is there
            length = float((rest[cmap[nxt]] - rest[c]).norm())
            floor_y = float(aim[side][2][1])                    # the ball's height where the foot stands flat
            flat_len = want[:, [0, 2]].norm(dim=-1).clamp_min(1e-9)
            pitch = torch.atan2(want[:, 1], flat_len)
            least = torch.asin(((floor_y - pos[c][:, 1]) / length).clamp(-1.0, 1.0))
            raised = ((least - pitch) / np.radians(RAISED_FULL_DEG)).clamp(0.0, 1.0)   # (T,) how far it pitched up
            pitch = torch.maximum(pitch, least)
            horiz = _heading(want, qrot(dp, (rest[cmap[nxt]] - rest[c]).expand(t, 3)), raised)
            want = torch.stack((horiz[:, 0] * torch.cos(pitch), torch.sin(pitch), horiz[:, 1] * torch.cos(pitch)), -1)
        carried = qrot(dp, (rest[cmap[nxt]] - rest[c]).expand(t, 3))
        delta[c] = qmul(qbetween(carried, want), dp)
    d = qfix(torch.stack(delta, 1))
    return Retargeted(
        ch, jm, d.numpy(), torch.stack(pos, 1).numpy(), float(motion.fps), float(s), dict(motion.metadata)
    )
