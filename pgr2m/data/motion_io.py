"""Read a motion from any of the files the CLI accepts as ``MOTION``.

* ``.npz`` — a :class:`~pgr2m.motion.Motion` written by ``Motion.save``;
* ``.npy`` of shape (T, 263) or (T, 251) — HumanML3D / KIT-ML features (un-normalised), recovered with
  ``features_to_joints``; a ``Mean.npy``/``Std.npy`` pair can be given to de-normalise first;
* ``.npy`` of shape (T, 22, 3) or (T, 21, 3) — joint positions in metres, Y up;
* ``.bvh`` — read with :mod:`pgr2m.data.bvh`, world positions by forward kinematics, converted to metres with Y up.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.skeleton import KIT, T2M
from pgr2m.motion import Motion

__all__ = ["load_motion", "MOTION_SUFFIXES"]

MOTION_SUFFIXES = (".npz", ".npy", ".bvh")


def load_motion(path: str | os.PathLike, fps: float | None = None, mean: np.ndarray | None = None,
                std: np.ndarray | None = None) -> Motion:
    """Load ``path`` as a Motion. ``fps`` overrides the frame rate of .npy inputs (default 20 for HumanML3D)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file (expected a motion: {', '.join(MOTION_SUFFIXES)})")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return Motion.load(path)
    if suffix == ".bvh":
        from pgr2m.data.bvh import read_bvh

        return read_bvh(path).to_motion()
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except ValueError as exc:
            raise InputError(f"{path}: cannot read as a numeric .npy ({exc})") from exc
        if not np.issubdtype(arr.dtype, np.number):
            raise InputError(f"{path}: expected a numeric array; got dtype {arr.dtype}")
        if not np.isfinite(arr).all():
            raise InputError(f"{path}: contains NaN or inf values")
        name = path.stem
        if arr.ndim == 2 and arr.shape[1] in (T2M.feature_dim, KIT.feature_dim):
            from pgr2m.data.features import features_to_joints

            if mean is not None and std is not None:
                arr = arr * std + mean
            skel = T2M if arr.shape[1] == T2M.feature_dim else KIT
            joints = features_to_joints(arr, skel)
            return Motion.from_joints(joints, fps=fps or skel.fps, skeleton=skel, source=name)
        if arr.ndim == 3 and arr.shape[1:] in ((22, 3), (21, 3)):
            skel = T2M if arr.shape[1] == 22 else KIT
            return Motion.from_joints(arr, fps=fps or skel.fps, skeleton=skel, source=name)
        raise InputError(
            f"{path}: array of shape {arr.shape} is not a motion; expected features (T, 263) / (T, 251) "
            "or joints (T, 22, 3) / (T, 21, 3)"
        )
    raise InputError(f"{path}: unknown motion file type {suffix!r}; expected one of {', '.join(MOTION_SUFFIXES)}")
