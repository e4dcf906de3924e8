"""Read a motion from any of the files the CLI accepts as ``MOTION``.

* ``.npz`` — a :class:`~pgr2m.motion.Motion` written by ``Motion.save``;
* ``.npy`` of shape (T, 263) or (T, 251) — HumanML3D / KIT-ML features (un-normalised), recovered with
  ``features_to_joints``; a ``Mean.npy``/``Std.npy`` pair can be given to de-normalise first;
* ``.npy`` of shape (T, 22, 3) or (T, 21, 3) — joint positions in metres, Y up;
* ``.bvh`` — read with :mod:`pgr2m.data.bvh`, world positions by forward kinematics, converted to metres with Y up
  (a file whose first pose stands along Z is read as Z up: ``metadata["source_up_axis"]``).

Every input is checked where it enters (shape, dtype, finite values within physical bounds, a scalar frame rate
within :data:`MAX_FPS`, a duration within :data:`MAX_SECONDS`); a bad one raises one
:class:`~pgr2m.errors.InputError` line naming the file, what was wrong and what was expected.

``t2m=True`` is for the consumers that read joints by their T2M meaning (pose codes, editing): a motion whose
joints are not HumanML3D's 22 in T2M order is retargeted through the importer's profiles
(:mod:`pgr2m.data.retarget`), matched by joint name, never reinterpreted by position; one that no profile fits is
refused.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import KIT, T2M
from pgr2m.motion import MAX_JOINT_M, Motion

if TYPE_CHECKING:
    from pgr2m.data.retarget import RetargetProfile

__all__ = ["load_motion", "to_t2m", "check_motion", "MOTION_SUFFIXES", "MAX_SECONDS", "MAX_FPS"]

MOTION_SUFFIXES = (".npz", ".npy", ".bvh")
MAX_SECONDS = 3600.0  # the longest motion read (frames / fps)
MAX_FRAMES = 1_000_000
MIN_FPS, MAX_FPS = 1.0, 1000.0
MAX_ABS_METRES = MAX_JOINT_M  # joint positions further than 10 km from the origin are not a character
MAX_ABS_FEATURE = 1e6


def check_motion(motion: Motion, source: str | os.PathLike) -> Motion:
    """Raise :class:`InputError` unless ``motion`` is within the bounds every command can afford."""
    if motion.num_frames < 1:
        raise InputError(f"{source}: the motion has no frames; expected at least one")
    if not MIN_FPS <= motion.fps <= MAX_FPS:
        raise InputError(f"{source}: frame rate {motion.fps:g} fps is out of range; expected {MIN_FPS:g} to "
                         f"{MAX_FPS:g} fps")
    if motion.num_frames > MAX_FRAMES or motion.duration_s > MAX_SECONDS:
        raise InputError(f"{source}: {motion.num_frames} frames at {motion.fps:g} fps ({motion.duration_s:.6g} s); "
                         f"expected at most {MAX_FRAMES} frames and {MAX_SECONDS:g} s")
    big = float(np.abs(motion.positions).max(initial=0.0))
    if big > MAX_ABS_METRES:
        raise InputError(f"{source}: joint positions reach {big:.3g} m from the origin; expected metres within "
                         f"±{MAX_ABS_METRES:g} m")
    return motion


def to_t2m(motion: Motion, source: str | os.PathLike = "motion", profile: RetargetProfile | None = None) -> Motion:
    """Put ``motion`` on HumanML3D's 22 joints in T2M order.

    A motion already there is returned as is; the T2M joints in another order (a BVH lists its joints depth
    first, as the BVH exporter writes them) are put back in T2M order; others are retargeted by joint names
    through ``profile``, or else the first profile of :data:`pgr2m.data.retarget.PROFILES` whose joints they
    have. A motion's positions are metres with Y up already: the profile maps joints only (its file units and
    up axis are those of the file the motion was read from, already converted).
    """
    from pgr2m.data.retarget import PROFILES, profile_matches, retarget_positions

    if motion.joint_names == T2M.joint_names and motion.parents == T2M.parents:
        return motion
    names = tuple(motion.joint_names)
    if sorted(names) == sorted(T2M.joint_names):
        perm = [names.index(n) for n in T2M.joint_names]
        if all(motion.parents[perm[j]] == (perm[p] if p >= 0 else -1) for j, p in enumerate(T2M.parents)):
            return Motion(T2M.joint_names, T2M.parents, motion.positions[:, perm], motion.fps,
                          metadata=dict(motion.metadata))
    for prof in [profile] if profile is not None else PROFILES.values():
        if profile is None and not profile_matches(prof, motion.joint_names):
            continue
        # positions are already metres with Y up: map the joints only
        prof = dataclasses.replace(prof, up_axis="Y", metres_per_unit=1.0)
        pos = retarget_positions(motion.positions.astype(np.float64), motion.joint_names, prof, str(source))
        meta = {**motion.metadata, "retargeted_from": prof.name}
        return Motion(T2M.joint_names, T2M.parents, pos.astype(np.float32), motion.fps, metadata=meta)
    shown = ", ".join(motion.joint_names[:6]) + (" …" if motion.num_joints > 6 else "")
    raise InputError(
        f"{source}: its {motion.num_joints} joints ({shown}) are not HumanML3D's 22-joint T2M skeleton and match no "
        f"retarget profile ({', '.join(PROFILES)}); expected a T2M motion or a rig of a known profile "
        "(import other rigs with 'pgr2m data import-bvh --profile map.json')"
    )


def load_motion(path: str | os.PathLike, fps: float | None = None, mean: np.ndarray | None = None,
                std: np.ndarray | None = None, t2m: bool = False) -> Motion:
    """Load ``path`` as a Motion.

    ``fps`` overrides the frame rate of .npy inputs (default 20 for HumanML3D);
    ``t2m`` returns it on the T2M skeleton (see :func:`to_t2m`)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file (expected a motion: {', '.join(MOTION_SUFFIXES)})")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; expected a motion file ({', '.join(MOTION_SUFFIXES)})")
    if fps is not None and not (np.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise InputError(f"fps {fps!r}: expected {MIN_FPS:g} to {MAX_FPS:g}")
    try:
        motion = check_motion(_read(path, fps, mean, std), path)
        return to_t2m(motion, path) if t2m else motion
    except InputError as exc:  # every message names the file
        if str(path) in str(exc):
            raise
        raise type(exc)(f"{path}: {exc}") from None


def _read(path: Path, fps: float | None, mean: np.ndarray | None, std: np.ndarray | None) -> Motion:
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return Motion.load(path)
    if suffix == ".bvh":
        from pgr2m.data.bvh import read_bvh

        return read_bvh(path).to_motion()
    if suffix == ".npy":
        return _read_npy(path, fps, mean, std)
    raise InputError(f"{path}: unknown motion file type {suffix!r}; expected one of {', '.join(MOTION_SUFFIXES)}")


def _read_npy(path: Path, fps: float | None, mean: np.ndarray | None, std: np.ndarray | None) -> Motion:
    expected = "features (T, 263) / (T, 251) or joints (T, 22, 3) / (T, 21, 3)"
    try:  # memory-mapped first: the header says what it is before anything big is read
        arr = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input
        raise InputError(f"{path}: cannot read as a numeric .npy ({type(exc).__name__}: "
                         f"{str(exc)[:200] or 'truncated or empty'}); expected {expected}") from None
    if not isinstance(arr, np.ndarray) or not (np.issubdtype(arr.dtype, np.floating)
                                               or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(f"{path}: expected a real numeric array; got dtype "
                         f"{getattr(arr, 'dtype', type(arr).__name__)}")
    features = arr.ndim == 2 and arr.shape[1] in (T2M.feature_dim, KIT.feature_dim)
    joints = arr.ndim == 3 and arr.shape[1:] in ((22, 3), (21, 3))
    if not (features or joints):
        raise InputError(f"{path}: array of shape {arr.shape} is not a motion; expected {expected}")
    if arr.shape[0] < 1:
        raise InputError(f"{path}: array of shape {arr.shape} has no frames; expected at least one")
    if arr.shape[0] > MAX_FRAMES:
        raise InputError(f"{path}: {arr.shape[0]} frames; expected at most {MAX_FRAMES}")
    try:
        arr = np.array(arr, dtype=np.float64)
    except Exception as exc:  # noqa: BLE001 - a truncated memory map fails only when read
        raise InputError(f"{path}: cannot read its data ({type(exc).__name__}); expected a whole .npy") from None
    if not np.isfinite(arr).all():
        raise InputError(f"{path}: contains NaN or inf values; expected finite numbers")
    limit = MAX_ABS_FEATURE if features else MAX_ABS_METRES
    if np.abs(arr).max() > limit:
        raise InputError(f"{path}: values reach {np.abs(arr).max():.3g}; expected "
                         + ("features" if features else "joint positions in metres") + f" within ±{limit:g}")
    name = path.stem
    if features:
        from pgr2m.data.recovery import features_to_joints_np

        if mean is not None and std is not None:
            arr = arr * std + mean
        skel = T2M if arr.shape[1] == T2M.feature_dim else KIT
        pos = features_to_joints_np(arr.astype(np.float32), skel.num_joints)
        return Motion.from_joints(pos, fps=fps or skel.fps, skeleton=skel, source=name)
    skel = T2M if arr.shape[1] == 22 else KIT
    if skel is T2M:
        _check_metres(path, arr)
    return Motion.from_joints(arr.astype(np.float32), fps=fps or skel.fps, skeleton=skel, source=name)


#: a joints .npy whose bones are within this factor of HumanML3D's (a child's to a giant's) is in metres
_METRES_BONE_RATIO = (0.3, 3.0)


def _check_metres(path: Path, arr: np.ndarray) -> None:
    """Refuse T2M joints ``arr`` (T, 22, 3) that are not in metres, naming the units they look like.

    The scale is the median over bones of each bone's median length over the frames against HumanML3D's own
    (:attr:`~pgr2m.geometry.skeleton.Skeleton.bone_lengths_m`): centimetres read as metres make a figure 170 m
    tall, which every tool downstream would take as it is."""
    canon = np.asarray(T2M.bone_lengths_m)
    bones = [j for j in range(1, 22) if canon[j] > 0.05]
    par = [T2M.parents[j] for j in bones]
    length = np.median(np.linalg.norm(arr[:, bones] - arr[:, par], axis=-1), axis=0)           # (B,)
    ratio = float(np.median(length / canon[bones]))
    lo, hi = _METRES_BONE_RATIO
    if lo <= ratio <= hi:
        return
    height = float(np.ptp(arr[0, :, 1]))
    hint = ("; they look like centimetres (divide by 100)" if 30 <= ratio <= 300 else
            "; they look like millimetres (divide by 1000)" if 300 < ratio <= 3000 else "")
    raise InputError(f"{path}: its bones are {ratio:.3g} × HumanML3D's (the figure {height:.3g} units tall); "
                     f"expected joint positions (T, 22, 3) in metres{hint}")
