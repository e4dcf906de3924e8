"""Continuing a motion past its last frame, so an edit that needs more of it has more: by the model, or a loop.

A faster pace over a span (:mod:`pgr2m.pipeline.locomotion`) replays more of the source than the span is long,
and the frames after the span go on from where the replay got to: on a short motion that runs past its last
frame. :func:`continue_motion` writes the rest: the motion is tokenized, its last C pose-code frames are the
base Transformer's **context** (as a shot's next segment continues the one before it,
:mod:`pgr2m.pipeline.shots`), new pose codes are sampled for the motion's own caption, the refine Transformer
adds their residual codes (backend ``"pgr2m"``), and the codes, the motion's and the new, are decoded at once.

The decoding is the model's own rendering of the codes, in its canonical frame: its part after the motion's
last frame is turned about +Y and moved so that its root and heading continue the motion's at that frame, and
the difference of pose at the junction fades out over :data:`JOIN_SECONDS`. A motion that was cleaned up
(``cleanup`` in its metadata) has the new frames cleaned up too (that fade moves planted feet); either way the
result is put on the motion's rig fitted on the motion's own frames, which stay the input's bit for bit.

A motion the model did not make (mocap, a file) goes on from its own frames instead, :func:`loop_motion`:
:func:`find_loop` finds the earlier frame most like its last (poses about the root and velocities, facing the
same way), and the frames after it follow the last one again, turned and moved along the floor, as often as
needed; the difference at each junction fades out in each joint's rotation. A walk or a run goes on stepping;
a motion whose end is like none of its frames (a gesture ending at rest after it began at rest moving) is
refused, and the edit holds its last frame as before.

Shapes: T frames (the motion), N new frames, T′ pose-code frames, J = 22 joints; metres, Y up.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
import torch

from pgr2m.cleanup import CleanupConfig, cleanup_motion
from pgr2m.errors import InputError
from pgr2m.geometry.ik import IKResult, solve_ik
from pgr2m.geometry.kinematics_np import forward_kinematics_np
from pgr2m.geometry.realise import realise
from pgr2m.geometry.rotations_np import qinv, qmul, qslerp
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion
from pgr2m.pipeline.generate import DEFAULT_CLEANUP, decode_codes
from pgr2m.pipeline.locomotion import heading_rad, turn_y
from pgr2m.pipeline.text_to_motion import BACKENDS, TextToMotionModel, check_guidance, check_refine_guidance
from pgr2m.posecodes import MODEL_STRIDE

__all__ = ["continue_motion", "loop_motion", "looped_time", "find_loop", "find_loops", "Loop", "JOIN_SECONDS",
           "CONTEXT_TOKENS"]

#: the pose-code frames of the motion the base Transformer continues from (C; 4 = 0.8 s, as a shot's segments)
CONTEXT_TOKENS = 4
#: the junction's difference of pose fades out over this long
JOIN_SECONDS = 0.4
_FLOOR = np.array([1.0, 0.0, 1.0])
#: a loop compares the motion's last this long with each earlier stretch as long
LOOP_WINDOW_SECONDS = 0.2
#: a loop goes back at least this far (a shorter one would repeat a fraction of a step)
LOOP_MIN_SECONDS = 0.5
#: a loop's score: pose distance (m) + this × velocity difference (m/s)
LOOP_SPEED_WEIGHT_S = 0.1
#: the most a loop's match may be off: the worst joint's distance about the root, and its velocity difference
#: as a share of the motion's peak joint speed (:class:`Loop`)
LOOP_MAX_POSE_M = 0.15
LOOP_MAX_SPEED_SHARE = 0.5
#: the best frames tried, in turn, until one makes a loop no faster at its junctions than the motion itself
LOOP_TRIES = 5
#: a loop's junctions may be this much faster than the motion's peak joint speed (2 %: the body moved to keep a
#: planted foot put while the other foot swings at its peak)
LOOP_JUNCTION_SLACK = 1.02
#: a foot slower than this along the floor stands (the one at a loop's junction is kept where it stands)
LOOP_STILL_FOOT_M_S = 0.3
#: ... and stands where its ankle and toe are this close to the lowest they go in the motion
LOOP_LOW_FOOT_M = 0.05


def _fall(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 1.0 - x * x * (3.0 - 2.0 * x)


def _joined(src: np.ndarray, tail: np.ndarray, fps: float) -> np.ndarray:
    """Return ``tail`` (n, J, 3), whose first frame stands for ``src``'s (T, J, 3) last, moved onto it.

    The tail is turned about +Y and moved along the floor so that its heading and the foot ``src`` stands on at
    its last frame continue there; the rest of the pose's difference at that frame fades out over
    :data:`JOIN_SECONDS` (fading the standing foot too would slide it while it is planted)."""
    q = src.shape[0] - 1
    phi = float(heading_rad(src[q:q + 1])[0] - heading_rad(tail[:1])[0])
    out = turn_y(tail - tail[0, 0] * _FLOOR, np.full(tail.shape[0], phi)) + src[q, 0] * _FLOOR
    feet = (T2M.contact_order[:2], T2M.contact_order[2:])                                # (ankle, toe) per leg
    speed = [np.linalg.norm(np.diff(src[max(q - 2, 0):q + 1, list(f)][..., [0, 2]], axis=0), axis=-1).max()
             if q >= 1 else 0.0 for f in feet]
    stand = list(feet[int(np.argmin(speed))])
    out = out + (src[q, stand] - out[0, stand]).mean(axis=0) * _FLOOR
    gap = src[q] - out[0]                                                               # (J, 3) the pose's jump
    gap[stand, 0] = 0.0
    gap[stand, 2] = 0.0
    fade = _fall(np.arange(out.shape[0]) / max(JOIN_SECONDS * fps, 1.0))
    return out + fade[:, None, None] * gap


@torch.no_grad()
def continue_motion(motion: Motion, model: TextToMotionModel, frames: int, *, seed: int = 0,
                    text: str | None = None) -> Motion:
    """Return ``motion`` (T frames) followed by ``frames`` frames the model writes as its continuation.

    The motion must be on the T2M joints at the model's frame rate (a motion the model made); ``text``: the
    caption to continue with (default: the motion's own). Backend: the motion's ``backend`` metadata (``"pgr2m"``
    or ``"como"``). The first T frames are the input's, bit for bit. Deterministic in ``seed``."""
    from pgr2m.pipeline.edit_codes import tokenize_motion

    if frames <= 0:
        return motion
    if tuple(motion.joint_names) != T2M.joint_names:
        raise InputError("continuing a motion needs it on the 22 T2M joints in T2M order")
    if abs(motion.fps - model.fps) > 1e-6:
        raise InputError(f"continuing a motion needs it at the model's {model.fps:g} fps; it is at {motion.fps:g}")
    backend = str(motion.metadata.get("backend", "pgr2m"))
    backend = backend if backend in BACKENDS else "pgr2m"
    caption = text if text is not None else str(motion.metadata.get("text", ""))
    codes = tokenize_motion(motion, model)
    t, tl = motion.num_frames, codes.pose.shape[0]
    max_tokens = model.base.config.max_tokens
    c = min(CONTEXT_TOKENS, tl, max_tokens - 1)
    n_new = min(-(-(t + frames - MODEL_STRIDE * tl) // MODEL_STRIDE) + 1, max_tokens - c)
    if MODEL_STRIDE * (tl + n_new) < t + frames:
        raise InputError(f"the model continues a motion by at most {MODEL_STRIDE * (max_tokens - c)} frames; "
                         f"{frames} were asked")
    gen = torch.Generator().manual_seed(int(seed) * 2 + 7)
    cond = model.prefix([caption], None, model.base.config)
    guidance = check_guidance(model, None)
    sample = model.base.sample(cond.vectors, cond.mask, lengths=torch.tensor([c + n_new]), greedy=False,
                               generator=[gen], context=codes.pose[tl - c:][None], guidance=guidance)
    pose = torch.cat([codes.pose, sample.codes[0, c:c + n_new].bool()])                  # (T′ + N′, 392)
    residual = None
    refine = backend == "pgr2m" and model.refine is not None and model.tokenizer.num_stages > 0
    if refine:
        rc = model.prefix([caption], None, model.refine.config)
        win = pose[tl - c:][None]                                                       # (1, C + N′, 392)
        keep = torch.zeros(1, model.tokenizer.num_stages, win.shape[1], dtype=codes.residual.dtype)
        keep[0, :, :c] = codes.residual[:, tl - c:]
        keep_mask = torch.zeros(1, win.shape[1], dtype=torch.bool)
        keep_mask[0, :c] = True
        res = model.refine.predict(rc.vectors, rc.mask, win, torch.tensor([win.shape[1]]), greedy=True,
                                   generator=[torch.Generator().manual_seed(int(seed) * 2 + 9)], keep=keep,
                                   keep_mask=keep_mask, guidance=check_refine_guidance(model, None))[0]
        residual = torch.cat([codes.residual, res[:, c:]], 1)                            # (S, T′ + N′)
    cleaned = DEFAULT_CLEANUP if motion.metadata.get("cleanup") else None
    decoded = decode_codes(model, pose, residual, backend, cleanup=cleaned).astype(np.float64)  # (4(T′+N′), J, 3)
    src = motion.positions.astype(np.float64)
    if decoded.shape[0] < t + frames:
        raise InputError("the continuation decoded too few frames")
    tail = _joined(src, decoded[t - 1:t + frames], motion.fps)     # the junction: the motion's last frame, in both
    out = np.concatenate([src, tail[1:]])                                               # (T + N, J, 3)
    kept = np.zeros(out.shape[0], dtype=bool)
    kept[:t] = True
    if cleaned is not None:     # the junction's fade moved planted feet: clean the new frames up (a model's feet)
        config = replace(cleaned, split_steps=False, own_foot_shape=False)
        out = cleanup_motion(replace(motion, positions=out.astype(np.float32), rotations=None), config,
                             keep=kept).motion.positions
    else:                       # on the motion's rig (fitted on its own frames)
        out = realise(out, motion.parents, motion.joint_names, motion.fps, rest_frames=kept if t >= 2 else None)
    out = np.asarray(out).astype(motion.positions.dtype)
    out[:t] = motion.positions
    meta = {**motion.metadata, "continued": {"frames": int(frames), "seed": int(seed), "text": caption}}
    return Motion(motion.joint_names, motion.parents, out, motion.fps, metadata=meta)


class Loop(NamedTuple):
    """Where a motion goes on from its own frames: frame ``start`` is the one most like its last frame.

    ``pose_m``: how far the worst joint is (about the root, facing the same way) between the motion's last
    ``window`` frames and those ending at ``start``, the mean over those frames; ``speed_m_s``: the same of the
    joints' velocities, or the worst joint's difference between the step leaving ``start`` and the one
    arriving at the last frame where that is more; ``period``: the frames one pass of the loop adds
    (T − 1 − ``start``)."""

    start: int
    period: int
    pose_m: float
    speed_m_s: float
    window: int


def _facing(j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3) joints → their poses about the root and their velocities (m/frame), each facing +Z."""
    h = heading_rad(j)
    pose = turn_y(j - j[:, :1] * _FLOOR, -h)
    vel = turn_y(np.diff(j, axis=0, prepend=j[:1]), -h)
    vel[0] = vel[1] if j.shape[0] > 1 else 0.0
    return pose, vel


def find_loops(positions: np.ndarray, fps: float, count: int = 1) -> list[Loop]:
    """Return up to ``count`` frames of ``positions`` (T, 22, 3) to go on from after its last, best first.

    The motion's last :data:`LOOP_WINDOW_SECONDS` are compared with every stretch as long that ends at least
    :data:`LOOP_MIN_SECONDS` before the last frame: poses about the root and velocities, facing the same way, so
    a walk's step is found wherever it went (:class:`Loop`; the score is the pose's distance plus
    :data:`LOOP_SPEED_WEIGHT_S` × the velocities'). Each frame returned is the best of its neighbourhood (no two
    within a window of each other). A motion too short for one raises :class:`InputError`."""
    j = np.asarray(positions, dtype=np.float64)
    t = j.shape[0]
    w = max(2, int(round(LOOP_WINDOW_SECONDS * fps)))
    gap = max(int(np.ceil(LOOP_MIN_SECONDS * fps)), int(np.ceil(JOIN_SECONDS * fps)) + 1)
    first, last = w - 1, t - 1 - gap
    if last < first:
        raise InputError(f"a motion of {t} frames is too short to go on from its own frames (at {fps:g} fps it "
                         f"needs at least {first + gap + 1})")
    pose, vel = _facing(j)
    ks = np.arange(first, last + 1)                                                      # candidate frames
    offs = np.arange(w)                                                                  # (w,) back from each
    # per frame the worst joint, over the window; the velocities also across the junction (the step leaving k
    # against the one arriving at the last frame)
    dp = np.linalg.norm(pose[ks[:, None] - offs] - pose[t - 1 - offs], axis=-1).max(axis=2).mean(axis=1)
    dv = np.linalg.norm(vel[ks[:, None] - offs] - vel[t - 1 - offs], axis=-1).max(axis=2).mean(axis=1)
    dv = np.maximum(dv, np.linalg.norm(vel[ks + 1] - vel[t - 1], axis=-1).max(axis=1)) * fps
    score = dp + LOOP_SPEED_WEIGHT_S * dv
    found: list[Loop] = []
    for i in np.argsort(score, kind="stable"):
        k = int(ks[i])
        if all(abs(k - f.start) >= w for f in found):
            found.append(Loop(k, t - 1 - k, float(dp[i]), float(dv[i]), w))
            if len(found) == count:
                break
    return found


def find_loop(positions: np.ndarray, fps: float) -> Loop:
    """Return the frame of ``positions`` (T, 22, 3) to go on from after its last: the best of :func:`find_loops`."""
    return find_loops(positions, fps)[0]


def loop_motion(motion: Motion, frames: int, *, cleanup: CleanupConfig | None = None) -> Motion:
    """Return ``motion`` (T frames) followed by ``frames`` frames of its own, from where it is most like its end.

    For a motion the model cannot continue (mocap, a file): the frames after a :func:`find_loops` frame follow the
    last one again, turned about +Y and moved along the floor to go on from it, as often as needed (the best of
    :data:`LOOP_TRIES` frames whose loop is no faster at its junctions than the motion itself). At each junction the
    difference of each joint's rotation (and of the root's place) fades out over :data:`JOIN_SECONDS` (twice that
    where the first is too fast) — rotations, not positions, so that a limb moving fast carries its correction with
    it and the bones keep their lengths — and the body is moved along the floor so that a foot the source stands on
    there stays put. ``cleanup``: the new frames are then cleaned up with it (None: they are left as made).

    A motion whose end is like none of its earlier frames raises :class:`InputError`, as a loop of it would jump:
    its match off by more than :data:`LOOP_MAX_POSE_M`, or its velocities by more than :data:`LOOP_MAX_SPEED_SHARE`
    of the motion's peak joint speed, or a junction faster than that peak (times :data:`LOOP_JUNCTION_SLACK`), for
    every frame tried. The first T frames are the input's, bit for bit; the new ones are on the rig fitted to them.
    Deterministic."""
    if frames <= 0:
        return motion
    if tuple(motion.joint_names) != T2M.joint_names:
        raise InputError("continuing a motion needs it on the 22 T2M joints in T2M order")
    src = motion.positions.astype(np.float64)
    t, fps = src.shape[0], motion.fps
    peak = float(np.linalg.norm(np.diff(src, axis=0), axis=-1).max() * fps) if t > 1 else 0.0
    ik = solve_ik(src, motion.parents, motion.joint_names, fps)              # the motion's rig
    refused = []
    for loop in find_loops(src, fps, LOOP_TRIES):
        if loop.pose_m > LOOP_MAX_POSE_M or loop.speed_m_s > LOOP_MAX_SPEED_SHARE * peak:
            refused.append(f"the motion's end is like none of its earlier frames: the nearest, frame {loop.start}, "
                           f"is {100 * loop.pose_m:.1f} cm and {loop.speed_m_s:.2f} m/s off (a loop takes at most "
                           f"{100 * LOOP_MAX_POSE_M:g} cm and {LOOP_MAX_SPEED_SHARE * peak:.2f} m/s, "
                           f"{LOOP_MAX_SPEED_SHARE:g} of its peak joint speed)")
            continue
        fast = np.inf
        for join_s in (JOIN_SECONDS, 2 * JOIN_SECONDS):       # a longer fade where the first is too fast
            n_join = int(np.ceil(join_s * fps))
            if n_join >= loop.period:
                break
            out = _looped(motion, ik, loop, frames, join_s)                            # (T + N, J, 3)
            speed = np.linalg.norm(np.diff(out, axis=0), axis=-1).max(axis=1) * fps   # (T + N − 1,)
            fast = max(float(speed[j:j + n_join + 1].max()) for j in range(t - 1, t + frames - 1, loop.period))
            if fast <= peak * LOOP_JUNCTION_SLACK:
                if cleanup is not None:          # (the fade slid a planted foot a little)
                    kept = np.zeros(out.shape[0], dtype=bool)
                    kept[:t] = True
                    out = cleanup_motion(replace(motion, positions=out.astype(np.float32), rotations=None),
                                         cleanup, keep=kept).motion.positions
                out = np.asarray(out).astype(motion.positions.dtype)
                out[:t] = motion.positions
                meta = {**motion.metadata, "continued": {"frames": int(frames), "loop_from": loop.start,
                                                         "loop_pose_m": round(loop.pose_m, 4),
                                                         "loop_speed_m_s": round(loop.speed_m_s, 3),
                                                         "join_s": join_s}}
                return Motion(motion.joint_names, motion.parents, out, motion.fps, metadata=meta)
        refused.append(f"a loop of the motion from its frame {loop.start} would move a joint at {fast:.2f} m/s "
                       f"at its junction, faster than the motion ever does ({peak:.2f} m/s, "
                       f"{100 * (LOOP_JUNCTION_SLACK - 1):g} % allowed)")
    raise InputError(refused[0] if len(refused) == 1 else f"{refused[0]}; nor do its next {len(refused) - 1} "
                     "best frames make a loop")


def looped_time(times: np.ndarray, num_frames: int, loop_from: int) -> np.ndarray:
    """Return the source frame each of ``times`` (n,) shows, frames of a :func:`loop_motion` result.

    ``num_frames``: the source's T; ``loop_from``: the frame it went on from (``metadata["continued"]
    ["loop_from"]``). Frames past the source's last replay its frames after ``loop_from`` again, and the last frame
    stands for ``loop_from`` (the loop's match), so a time between two replayed frames stays between their source
    frames. Fractional times and NaN (unknown) pass through."""
    tau = np.asarray(times, dtype=np.float64)
    period = num_frames - 1 - loop_from
    past = tau > num_frames - 1
    out = tau.copy()
    out[past] = loop_from + np.mod(tau[past] - (num_frames - 1), period)
    return out


def _looped(motion: Motion, ik: IKResult, loop: Loop, frames: int, join_s: float) -> np.ndarray:
    """(T + N, J, 3) float64: ``motion`` (T frames) and ``frames`` more of its own from ``loop``.

    On its rig ``ik``, each junction faded over ``join_s``."""
    src = motion.positions.astype(np.float64)
    t = src.shape[0]
    rot, trans = ik.local_rotations, ik.translations.copy()                       # (T, J, 4), (T, J, 3)
    k = loop.start
    fade = _fall(np.arange(loop.period + 1) / max(join_s * motion.fps, 1.0))[:, None]         # (P + 1, 1)
    last_rot, last_root = rot[t - 1], trans[t - 1, 0]                # the frame each pass goes on from
    rots, roots = [rot], [trans[:, 0]]
    src_heading = heading_rad(src)
    facing = float(src_heading[t - 1])                              # the heading of the frame gone on from
    made = t
    while made < t + frames:       # one pass: the source's frames k … T − 1 again, from the last frame made
        phi = facing - float(src_heading[k])
        yaw = np.array([np.cos(phi / 2), 0.0, np.sin(phi / 2), 0.0])
        r = rot[k:].copy()                                                           # (P + 1, J, 4)
        r[:, 0] = qmul(yaw, r[:, 0])
        root = turn_y((trans[k:, 0] - trans[k, 0] * _FLOOR)[:, None], np.full(loop.period + 1, phi))[:, 0]
        root += last_root * _FLOOR
        # the pose's difference at the junction, each joint's own rotation, fades out (a rotation, so a limb
        # moving fast carries its correction with it)
        delta = qmul(last_rot, qinv(r[0]))                                           # (J, 4)
        r = qmul(qslerp(np.broadcast_to([1.0, 0.0, 0.0, 0.0], r.shape), np.broadcast_to(delta, r.shape),
                        np.broadcast_to(fade, r.shape[:2])), r)
        root = root + fade * (last_root - root[0])
        rots.append(r[1:])
        roots.append(root[1:])
        last_rot, last_root = r[-1], root[-1]
        facing = float(src_heading[t - 1]) + phi      # the fade is over by then: the source's last frame, turned
        made += loop.period
    rot_all = np.concatenate(rots)[:t + frames]
    tr = np.concatenate([trans, np.broadcast_to(trans[t - 1], (made - t,) + trans.shape[1:])])[:t + frames].copy()
    tr[:, 0] = np.concatenate(roots)[:t + frames]
    if len(ik.animated) > 1:               # translating children of the root keep the source's translations
        cyc = np.concatenate([np.arange(t)] + [np.arange(k + 1, t)] * ((made - t) // loop.period))[:t + frames]
        for c in ik.animated[1:]:
            tr[:, c] = trans[cyc, c]
    out = forward_kinematics_np(rot_all, tr, tuple(motion.parents))[0]                  # (T + N, J, 3)
    return _keep_standing_foot(out, src, loop, motion.fps, join_s)


def _keep_standing_foot(out: np.ndarray, src: np.ndarray, loop: Loop, fps: float, join_s: float) -> np.ndarray:
    """Move the frames after each junction along the floor so that the feet the source stands on stay put.

    The junction's fade turns the legs, which would slide a planted foot. Over the fade, wherever the source's own
    frame (after the loop frame) has a foot standing (slower than :data:`LOOP_STILL_FOOT_M_S` along the floor,
    within :data:`LOOP_LOW_FOOT_M` of its lowest), the body is moved back by that foot's drift from the frame
    before, and the frames after keep the last shift, so the path stays continuous. ``out`` (T + N, J, 3),
    ``src`` (T, J, 3)."""
    t = src.shape[0]
    feet = (list(T2M.contact_order[:2]), list(T2M.contact_order[2:]))                  # (ankle, toe) per leg
    flat = src[:, :, [0, 2]]
    speed = np.linalg.norm(np.diff(flat, axis=0, prepend=flat[:1]), axis=-1) * fps      # (T, J) arriving
    low = src[:, :, 1] - src[:, :, 1].min(axis=0) < LOOP_LOW_FOOT_M                      # (T, J) near its floor
    n_join = int(np.ceil(join_s * fps))
    out = out.copy()
    for j in range(t - 1, out.shape[0] - 1, loop.period):                  # each junction, in turn
        for i in range(1, min(n_join, out.shape[0] - 1 - j) + 1):
            f = loop.start + i                                              # the source frame this one replays
            legs = [leg for leg in feet if speed[f, leg].max() < LOOP_STILL_FOOT_M_S and low[f, leg].all()]
            if len(legs) != 1:        # none, or both: a body shift cannot keep two feet (the clean-up's IK does)
                continue
            planted = legs[0]
            drift = (out[j + i, planted] - out[j + i - 1, planted])[:, [0, 2]].mean(axis=0)
            drift -= (src[f, planted] - src[f - 1, planted])[:, [0, 2]].mean(axis=0)   # the source's own (≈ 0)
            out[j + i:, :, 0] -= drift[0]
            out[j + i:, :, 2] -= drift[1]
    return out
