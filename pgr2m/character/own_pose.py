"""Posing a character's own skeleton exactly: a take put back on its file, and an edit of it spliced in.

A motion on a character's own joints (a take read from its BVH, cleaned up, or an edit of it) needs no
transfer: :func:`pose_deltas` turns each joint so that its children are where the motion has them — with one
child the shortest turn from where its parent carried it (its twist is the parent's, as the transfer's), with
several the best rotation of them all (Kabsch), which a rigid joint group meets exactly — and :func:`posed`
poses the skeleton with those rotations again (forward kinematics from the character's rest offsets).

:func:`onto_take` puts an edit back on the take it was made from. The edit is made on the 22 T2M joints, so
the frames it changed are transferred onto the take's skeleton (:func:`pgr2m.character.transfer.retarget`,
a few millimetres off the T2M joints at the collars and a straight knee); the frames it kept are the take's
own, exactly; and the transfer's difference from the take at the frames on either side of each changed run —
a rotation per joint, and the pelvis's place — is spread across the run, so that there is no step at the seams.

Shapes: T frames, J the character's joints; quaternions (w, x, y, z); metres, Y up.
"""

from __future__ import annotations

import numpy as np

from pgr2m.character.mapping import JointMap, map_joints
from pgr2m.character.skeleton import Character
from pgr2m.cleanup.contacts import contact_runs
from pgr2m.errors import InputError
from pgr2m.geometry.kinematics_np import children
from pgr2m.geometry.rotations_np import matrix_to_quat, qbetween, qinv, qmul, qrot, qslerp
from pgr2m.motion import Motion, frames_around, positions_at

__all__ = ["OWN_BONE_TOLERANCE_M", "pose_deltas", "posed", "same_bones", "file_turns", "onto_take"]

#: a motion on a character's own joints whose bones are this close to the character's is posed on it exactly
OWN_BONE_TOLERANCE_M = 0.001


def same_bones(character: Character, positions: np.ndarray, pelvis: int) -> bool:
    """Say whether the joints ``positions`` (T, J, 3) keep the character's bone lengths.

    Each bone's median length over the frames within :data:`OWN_BONE_TOLERANCE_M` of the character's; the pelvis's
    own offset (it travels) and the joints above it aside."""
    rest = character.rest_positions.astype(np.float64)
    above = set(character.ancestors(pelvis))
    for c, p in enumerate(character.parents):
        if p < 0 or c == pelvis or c in above:
            continue
        length = float(np.median(np.linalg.norm(positions[:, c] - positions[:, p], axis=-1)))
        if abs(length - float(np.linalg.norm(rest[c] - rest[p]))) > OWN_BONE_TOLERANCE_M:
            return False
    return True


def pose_deltas(character: Character, positions: np.ndarray, pelvis: int,
                reference: np.ndarray | None = None) -> np.ndarray:
    """Return (T, J, 4) each joint's world rotation from the character's rest pose, posing ``positions``.

    The rotation puts the joint's children where ``positions`` (T, J, 3) has them, from the pelvis down (the
    joints above it: identity). ``reference`` (T, J, 4): each joint's turn relative to its parent to stay near
    (the take's own file, :func:`file_turns`) — a joint with one child is turned the shortest way from its
    parent's turn composed with that, so it keeps the file's twist, and a leaf (the head, hands and toes of a
    mocap file, each ending in a zero-length End Site, which no position shows) takes it as it is; relative to
    the parent, so a body turned as a whole (after "turn left") turns them with it. None: from the parent's
    turn, and a leaf turned as its parent."""
    pos = np.asarray(positions, dtype=np.float64)
    rest = character.rest_positions.astype(np.float64)                                 # (J, 3)
    t, j = pos.shape[:2]
    above = set(character.ancestors(pelvis))
    kids = children(tuple(character.parents))
    delta = np.zeros((t, j, 4))
    delta[..., 0] = 1.0
    for c in range(j):                                 # parents come first in a character's joint order
        p = character.parents[c]
        if c in above:
            continue
        dp = delta[:, p] if p >= 0 and c != pelvis else delta[:, c]
        base = dp if reference is None else qmul(dp, reference[:, c])
        if not kids[c]:
            delta[:, c] = base
        elif len(kids[c]) == 1:
            k = kids[c][0]
            carried = qrot(base, np.broadcast_to(rest[k] - rest[c], (t, 3)))
            delta[:, c] = qmul(qbetween(carried, pos[:, k] - pos[:, c]), base)
        else:                                          # the rotation of the group that fits all its children
            a = rest[kids[c]] - rest[c]                                                # (K, 3) at rest
            b = pos[:, kids[c]] - pos[:, c:c + 1]                                      # (T, K, 3) now
            u, _, vt = np.linalg.svd(np.einsum("ki,tkj->tij", a, b))
            fix = np.ones((t, 3))
            fix[:, 2] = np.sign(np.linalg.det(np.einsum("tij,tjk->tik", u, vt)))
            delta[:, c] = matrix_to_quat(np.einsum("tji,tj,tkj->tik", vt, fix, u))    # V·diag·Uᵀ: a → b
    return delta


def posed(character: Character, delta: np.ndarray, pelvis: int, pelvis_at: np.ndarray,
          above_at: np.ndarray) -> np.ndarray:
    """Return (T, J, 3) the character posed by world rotations ``delta`` (T, J, 4) from its rest pose.

    Its pelvis at ``pelvis_at`` (T, 3) and the joints above the pelvis where ``above_at`` (T, J, 3) has them."""
    rest = character.rest_positions.astype(np.float64)
    above = set(character.ancestors(pelvis))
    out = np.array(above_at, dtype=np.float64, copy=True)
    out[:, pelvis] = pelvis_at
    for c, p in enumerate(character.parents):
        if p < 0 or c == pelvis or c in above:
            continue
        out[:, c] = out[:, p] + qrot(delta[:, p], np.broadcast_to(rest[c] - rest[p], (out.shape[0], 3)))
    return out


def file_turns(character: Character, frames: int, times=None) -> np.ndarray | None:
    """Return (T, J, 4) a BVH character's own file's turns, each joint's relative to its parent; None without.

    That is a Y-up BVH file with ``frames`` frames (:attr:`Character.turns`, its rotation channels: its zero pose
    is the character's rest, so a channel's turn is the joint's turn from rest relative to its parent).
    ``times`` (T,): the file's frame each frame shows (an edit that re-timed the take, :func:`onto_take`), the
    turns taken there — between two frames, slerped; NaN (a frame no file frame shows), no turn."""
    turns = character.turns
    if turns is None or turns.shape[0] != frames:
        return None
    if times is None:
        return turns
    tau = np.asarray(times, dtype=np.float64)
    if tau.shape != (frames,):
        return turns
    return _turns_at(turns, tau)


def _turns_at(turns: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(n, J, 4) ``turns`` (T, J, 4) at frames ``tau`` (n,), slerped between two; NaN: identity."""
    out = np.zeros(tau.shape + turns.shape[1:])
    out[..., 0] = 1.0
    ok = np.isfinite(tau)
    lo, hi, f = frames_around(tau[ok], turns.shape[0])
    j = turns.shape[1]
    out[ok] = qslerp(turns[lo], turns[hi], np.broadcast_to(f[:, None], (f.shape[0], j)))
    return out


def _take_at(character: Character, own: np.ndarray, d_own: np.ndarray, pelvis: int,
             tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the take at its frames ``tau`` (T,): joints (T, J, 3) and world rotations (T, J, 4) from rest.

    ``own`` (T, J, 3), ``d_own`` (T, J, 4): the take's frames and their :func:`pose_deltas`. A whole frame is the
    take's exactly; between two, each joint's rotation slerped and the pelvis (and the joints above it) moved
    linearly, posed again with the character's bones; NaN: the frame's own (no frame of the take is shown)."""
    t, j = own.shape[:2]
    pos, delta = own.copy(), d_own.copy()
    ok = np.isfinite(tau)
    lo, hi, f = frames_around(tau[ok], t)
    idx = np.flatnonzero(ok)
    whole = f == 0.0
    pos[idx[whole]], delta[idx[whole]] = own[lo[whole]], d_own[lo[whole]]
    part = idx[~whole]
    if part.size:
        lo_p, hi_p, fp = lo[~whole], hi[~whole], f[~whole]
        delta[part] = qslerp(d_own[lo_p], d_own[hi_p], np.broadcast_to(fp[:, None], (fp.shape[0], j)))
        at = own[lo_p] * (1.0 - fp)[:, None, None] + own[hi_p] * fp[:, None, None]
        pos[part] = posed(character, delta[part], pelvis, at[:, pelvis], at)
    return pos, delta


def _t2m_at(given: Motion, tau: np.ndarray) -> np.ndarray:
    """Return (T, 22, 3) the T2M motion the edit was made from at its frames ``tau`` (T,).

    Linearly between two, as the edit's re-timing samples it (:mod:`pgr2m.pipeline.locomotion`); NaN: the frame's
    own."""
    src = given.positions.astype(np.float64)
    out = src.copy()
    ok = np.isfinite(tau)
    out[ok] = positions_at(src, tau[ok])
    return out


def _joints_kept(edited: Motion, given: Motion | None, src: np.ndarray | None, character: Character,
                 cmap: dict[str, int]) -> np.ndarray:
    """(T, J) whether each character joint's turn is the take's own in each frame of the edit.

    A joint whose T2M counterpart has the same vectors to its T2M children in the edit as in ``src`` (T, 22, 3;
    ``given``, the T2M motion the edit was made from, at the frames the edit shows, within 0.1 mm) is turned as
    the take turns it: the edit did not move what it turns (the legs and the other arm when an arm is raised).
    Any other joint, and one without a counterpart, is the transfer's. ``given`` None: none is kept."""
    t, j = edited.num_frames, character.num_joints
    out = np.zeros((t, j), dtype=bool)
    if given is None or src is None or tuple(given.joint_names) != tuple(edited.joint_names):
        return out
    names = list(edited.joint_names)
    kids = children(tuple(edited.parents))
    ed = edited.positions.astype(np.float64)
    for name, c in cmap.items():
        if name not in names:
            continue
        n = names.index(name)
        if not kids[n]:
            continue
        moved = np.linalg.norm((ed[:, kids[n]] - ed[:, n:n + 1]) - (src[:, kids[n]] - src[:, n:n + 1]), axis=-1)
        out[:, c] = moved.max(axis=1) <= 1e-4
    return out


def onto_take(edited: Motion, take: Motion, character: Character, kept: np.ndarray | None = None,
              joint_map: JointMap | None = None, given: Motion | None = None,
              take_time: np.ndarray | None = None) -> Motion:
    """Return an edit of ``take`` on the take's own skeleton: its ``kept`` (T,) frames the take's, exactly.

    ``edited``: the edit, on any joints :func:`~pgr2m.character.transfer.retarget` takes (the 22 T2M joints);
    ``take``: the motion it was made from, on ``character``'s own joints (the file both were read from); ``kept``:
    the frames the edit left as they were (None: those where ``edited`` is ``given`` at the whole frame it shows).
    The other frames are the edit transferred onto the character, turned and moved by the transfer's difference
    from the take at the kept frames on either side of their run, which fades from one side's to the other's
    across it (a run at an end takes its one side's). ``given``: the T2M motion the edit was made from; in the
    changed frames a joint the edit did not turn is then the take's own (:func:`_joints_kept`: raise an arm, and
    the legs and the other arm stay the file's). ``take_time`` (T,): the take's frame each frame of the edit
    shows (:attr:`pgr2m.pipeline.edit.EditResult.source_time`: "walk faster" replays the take faster and goes on
    from the frame it reached; fractional between two, NaN for none); "the take's" is then the take at that
    frame, and the result's metadata keeps it (``on_take["take_time"]``) for the file's own turns when it is
    written (:func:`file_turns`). None: each frame its own."""
    from pgr2m.character.transfer import RetargetConfig, retarget

    if tuple(take.joint_names) != tuple(character.joint_names) or tuple(take.parents) != tuple(character.parents):
        raise InputError(f"the take is not on {character.name!r}'s own joints ({take.num_joints} joints, "
                         f"{character.num_joints} expected)")
    t = take.num_frames
    tau = np.arange(t, dtype=np.float64) if take_time is None else np.asarray(take_time, dtype=np.float64)
    if tau.shape != (t,) or (np.isfinite(tau) & ((tau < 0) | (tau > t - 1))).any():
        raise InputError(f"an edit of a {t}-frame take needs a ({t},) take_time of frames 0 … {t - 1} (or NaN); "
                         f"got shape {tau.shape}")
    src = None if given is None else _t2m_at(given, tau)                              # (T, 22, 3) as shown
    if kept is None:
        if src is None:
            raise InputError("onto_take needs the frames the edit kept, or the motion it was made from (given)")
        kept = (np.abs(edited.positions.astype(np.float64) - src) <= 1e-6).all(axis=(1, 2)) & (tau == np.floor(tau))
    kept = np.asarray(kept, dtype=bool)
    if edited.num_frames != t or kept.shape != (t,):
        raise InputError(f"an edit of a {t}-frame take needs {t} frames and a ({t},) mask of the frames it kept; "
                         f"got {edited.num_frames} frames and a mask of shape {kept.shape}")
    jm = joint_map or map_joints(character)
    cmap = jm.mapped()
    pelvis = cmap["pelvis"]
    own = take.positions.astype(np.float64)                                           # (T, J, 3)
    if not same_bones(character, own, pelvis):
        raise InputError(f"the take's bones are not {character.name!r}'s (more than "
                         f"{OWN_BONE_TOLERANCE_M * 1000:g} mm off)")
    config = RetargetConfig(stand_feet=False, start="motion")   # the take's own feet, where the take has them
    moved = retarget(edited, character, jm, config).positions.astype(np.float64)      # (T, J, 3) transferred
    # both posed with the file's own turns as the reference for what positions leave open (a joint's twist): the
    # transfer's turns and the take's then differ by what the positions differ by, not by a twist (without it a
    # run's thigh differed by a 34° twist at the seam, and that "correction", carried across a looped tail, swung
    # the leg 31 cm: an audit)
    own, d_own = _take_at(character, own, pose_deltas(character, own, pelvis, file_turns(character, t)), pelvis,
                          tau)                                                          # the take as shown
    d_moved = pose_deltas(character, moved, pelvis, file_turns(character, t, tau))
    delta, root = d_own.copy(), own[:, pelvis].copy()
    for a, b in contact_runs(~kept):              # a run the edit changed: the transfer, turned onto the take's seams
        sides = [i for i in (a - 1, b) if 0 <= i < t]
        turn = {i: qmul(d_own[i], qinv(d_moved[i])) for i in sides}                    # (J, 4) per seam
        shift = {i: own[i, pelvis] - moved[i, pelvis] for i in sides}                  # (3,)
        if not sides:                                                                  # nothing kept at all
            delta[a:b], root[a:b] = d_moved[a:b], moved[a:b, pelvis]
            continue
        first, last = sides[0], sides[-1]
        s = (np.arange(a, b) - (a - 1)) / (b - a + 1.0) if len(sides) == 2 else np.zeros(b - a)   # (n,)
        n, j = b - a, character.num_joints
        turned = qslerp(np.broadcast_to(turn[first], (n, j, 4)), np.broadcast_to(turn[last], (n, j, 4)),
                        np.broadcast_to(s[:, None], (n, j)))
        delta[a:b] = qmul(turned, d_moved[a:b])
        root[a:b] = moved[a:b, pelvis] + (1.0 - s)[:, None] * shift[first] + s[:, None] * shift[last]
    own_turn = _joints_kept(edited, given, src, character, cmap) & ~kept[:, None]   # (T, J)
    delta[own_turn] = d_own[own_turn]
    hips = list(edited.joint_names).index("pelvis") if "pelvis" in edited.joint_names else None
    if src is not None and hips is not None and own_turn[:, pelvis].any():     # a pelvis the edit left: its place
        left = np.abs(edited.positions[:, hips] - src[:, hips]).max(axis=-1) <= 1e-4                 # is the take's
        still = own_turn[:, pelvis] & left
        root[still] = own[still, pelvis]
    out = posed(character, delta, pelvis, root, own)
    out[kept] = own[kept]
    on_take = {"character": character.name, "kept_frames": int(kept.sum())}
    if take_time is not None:
        on_take["take_time"] = [None if not np.isfinite(x) else float(x) for x in tau]
    meta = {**edited.metadata, "on_take": on_take}
    return Motion(take.joint_names, take.parents, out.astype(take.positions.dtype), take.fps, metadata=meta)
